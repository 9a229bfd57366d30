"""``airship-replay``: replay a recorded flight.

- ``airship-replay LOG.mcap`` (a flight log, a file with its rotated successors or a folder;
  also an older ``.jsonl`` telemetry log): its telemetry onto Zenoh with the original timing
  (the log's step clock), so ``airship-gcs`` shows the past flight as it looked live.
  ``--speed F``, ``--start T``, ``--end T`` (from the first sample: seconds, or ``90m``, ``23h``);
  in an MCAP log ``--start`` seeks through the files' indexes, it does not read what precedes.
- ``airship-replay LOG.tlog``: the same onto Zenoh, converting the MAVLink state (any vehicle:
  AIRSHIP_STATE, ODOMETRY, LOCAL_POSITION_NED/GLOBAL_POSITION_INT + ATTITUDE) to telemetry.
- ``airship-replay LOG.tlog --mavlink URL``: play the recorded vehicle's frames onto MAVLink
  (``udpin:HOST:PORT`` to wait for a controller, ``udpout:HOST:PORT`` towards a GCS).
- ``airship-replay LOG.tlog --rerun``: feed the recorded states through the controller offline
  and compare the recomputed setpoints with the recorded ones (bit-exact for lockstep flights).
A damaged log is replayed up to the damage, a warning names the byte offset, and the exit
status is 1 (as ``airship-fc plot`` of it); a log with nothing to replay is an error (exit 2).
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import logging
import sys
import time
from pathlib import Path

from airship_fc.analysis.flightlog import LogError, mavlink_flight, rerun_tlog
from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.errors import AirshipFcError
from airship_fc.mavlink.enums import NON_VEHICLE_TYPES
from airship_fc.mavlink.link import MavlinkEndpoint
from airship_fc.mavlink.state import StateAssembler
from airship_fc.scenario import load_scenario
from airship_fc.telemetry import payloads
from airship_fc.telemetry.jsonl import read_telemetry_log
from airship_fc.telemetry.mcap_read import LogReader
from airship_fc.telemetry.schema import key
from airship_fc.telemetry.zenoh_bus import DEFAULT_ENDPOINT, open_session

log = logging.getLogger(__name__)


def _wait_until(t_target: float) -> None:
    while True:
        dt = t_target - time.perf_counter()
        if dt <= 0:
            return
        time.sleep(dt if dt > 0.002 else 0.0)  # sleep, then yield in short steps near the deadline


def telemetry_samples(path: Path):
    """``(t_s relative, key, payload_json)`` from a telemetry log, and the damage (or None)."""
    out = []
    for key_expr, payload in read_telemetry_log(path, strict=False):
        out.append((payload.get("wall_time_unix_s", 0.0), key_expr, json.dumps(payload)))
    damage = read_telemetry_log.error
    if out:
        t0 = out[0][0]
        out = [(t - t0, k, p) for t, k, p in out]
    return out, damage


def duration_s(text: str) -> float:
    """``5400``, ``5400s``, ``90m``, ``1.5h``, ``2d`` -> seconds."""
    units = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}
    t = str(text).strip()
    try:
        return float(t[:-1]) * units[t[-1]] if t and t[-1] in units else float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds or a duration like 90m, 23h, got {text!r}") from None


class McapSamples:
    """The telemetry of an MCAP log from ``start`` s to ``end`` s (after its first message),
    read lazily through the index: ``(t_s relative, key, payload_json)``; ``damage`` after."""

    def __init__(self, path: Path, start: float, end: float | None):
        self.reader = LogReader.open(path)
        self.t0 = self.reader.start_ns()
        if self.t0 is None:
            raise LogError(f"{path}: no message in this log" + (f" ({'; '.join(self.reader.damage)})"
                                                                 if self.reader.damage else ""))
        self.start_ns = self.t0 + round(start * 1e9)
        self.end_ns = None if end is None else self.t0 + round(end * 1e9) + 1
        self.count = 0

    @property
    def damage(self):
        return "; ".join(self.reader.damage) or None

    def __iter__(self):
        for m in self.reader.messages(start_ns=self.start_ns, end_ns=self.end_ns):
            if m.encoding == "json" and not m.topic.endswith("/truth") and self.reader.payload(m) is not None:
                self.count += 1  # (a message that is no payload of the schema is refused, counted, not put on Zenoh)
                yield (m.log_time_ns - self.t0) * 1e-9, m.topic, m.data.decode()


def tlog_samples(path: Path, vehicle_id: str):
    """Telemetry samples made from a tlog's vehicle state and heartbeats (any MAVLink vehicle)."""
    flight = mavlink_flight(path)
    asm = StateAssembler()
    out, seq = [], {"state": 0, "status": 0}
    t0 = flight.messages[0][0] if flight.messages else 0.0
    note = None if flight.is_airship in (None, True) else f"not an airship: MAV_TYPE {flight.vehicle_type}"
    for t, m, s in flight.vehicle_states(asm):
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() != flight.controller_component \
                and m.type not in NON_VEHICLE_TYPES:
            fields = payloads.status(mode=f"custom {m.custom_mode}", failsafe_flags=[], lockstep=False,
                                     state_source=asm.best_source(t), replayed_from=str(path), note=note)
            topic, fields_ = "status", fields
        elif s is not None:
            topic, fields_ = "state", payloads.state(s.y, s.x, s.source)
        else:
            continue
        p = payloads.envelope(topic, vehicle_id, seq[topic], s.step if topic == "state" else None, t - t0, t, fields_)
        seq[topic] += 1
        out.append((t - t0, key(vehicle_id, topic), json.dumps(p)))
    return out, flight.damage


def replay_zenoh(samples, speed: float, start: float, end: float | None, listen, connect, quiet: bool,
                 wait_s: float = 5.0, t_begin: float | None = None) -> int:
    """Put ``samples`` ((t_s, key, payload_json), in time order, read lazily) from ``start`` to
    ``end`` onto Zenoh at ``speed``; returns how many. ``t_begin``: when the replay started
    (perf_counter), for the time-to-first-sample it reports."""
    t_begin = time.perf_counter() if t_begin is None else t_begin
    chosen = (s for s in samples if s[0] >= start and (end is None or s[0] <= end))
    first = next(chosen, None)
    if first is None:
        return 0
    log.info("first sample (t = %.3f s) read %.3f s after airship-replay started (the log opened)", first[0],
             time.perf_counter() - t_begin)
    session = open_session("peer", listen, connect)
    pubs: dict = {}
    n = 0
    try:
        pubs[first[1]] = session.declare_publisher(first[1])
        # wait (up to wait_s) for a subscriber, so that the first samples are not lost
        t_wait = time.monotonic()
        while time.monotonic() - t_wait < wait_s and not pubs[first[1]].matching_status.matching:
            time.sleep(0.02)
        time.sleep(0.05)
        t_wall0 = time.perf_counter()
        for t, key_expr, payload in itertools.chain([first], chosen):
            pub = pubs.get(key_expr)
            if pub is None:
                pub = pubs[key_expr] = session.declare_publisher(key_expr)
            _wait_until(t_wall0 + (t - start) / speed)
            pub.put(payload.encode())
            n += 1
        time.sleep(0.2)
    finally:
        for p in pubs.values():
            p.undeclare()
        session.close()
    if not quiet:
        log.info("%d samples replayed onto Zenoh at %gx", n, speed)
    return n


def replay_mavlink(path: Path, url: str, speed: float, start: float, end: float | None, quiet: bool):
    """Play the tlog's vehicle frames onto ``url``; returns (frames played, the damage the log
    was read up to or None). A log with no frame of a vehicle is an error."""
    flight = mavlink_flight(path)
    vehicle = flight.vehicle_system
    t0 = flight.messages[0][0] if flight.messages else 0.0
    chosen = [(t - t0, bytes(m.get_msgbuf())) for t, m in flight.of_vehicle()
              if t - t0 >= start and (end is None or t - t0 <= end)]
    if not chosen:
        raise LogError(f"{path}: nothing to replay" + (" in --start/--end" if flight.messages else "")
                       + (f" ({flight.damage})" if flight.damage else ""))

    async def play():
        ep = MavlinkEndpoint(url, 255, 0)
        await ep.open()
        try:
            if ep.url.kind == "udpin":
                while not ep.peers:  # wait for a controller or GCS to say hello
                    await asyncio.sleep(0.05)
            t_wall0 = time.perf_counter()
            for t, raw in chosen:
                delay = t_wall0 + (t - start) / speed - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                ep.forward(raw)
        finally:
            ep.close()

    asyncio.run(play())
    if not quiet:
        log.info("%d frames of system %s replayed onto %s at %gx", len(chosen), vehicle, url, speed)
    return len(chosen), flight.damage


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="airship-replay", description=__doc__.split("\n\n")[0])
    p.add_argument("log", type=Path, help="flight log (.mcap, or a folder of them), telemetry log (.jsonl) or "
                                          "MAVLink tlog (.tlog)")
    p.add_argument("--speed", type=float, default=1.0, help="time factor (default 1: original timing)")
    p.add_argument("--start", type=duration_s, default=0.0, help="from the first sample: seconds, or 90m, 23h")
    p.add_argument("--end", type=duration_s, default=None, help="from the first sample: seconds, or 90m, 23h")
    p.add_argument("--mavlink", default=None, help="replay a tlog's vehicle frames onto this MAVLink URL")
    p.add_argument("--rerun", action="store_true", help="recompute the setpoints offline and compare")
    p.add_argument("--scenario", default=None, help="scenario for --rerun (default: the paper's)")
    p.add_argument("--law", default=None)
    p.add_argument("--observer", default=None)
    p.add_argument("--zenoh-listen", action="append", default=None,
                   help="Zenoh endpoint to listen on, as the live service does (default tcp/127.0.0.1:7447 "
                        "unless --zenoh-connect is given)")
    p.add_argument("--zenoh-connect", action="append", default=None)
    p.add_argument("--vehicle-id", default="1", help="vehicle id for samples made from a tlog")
    p.add_argument("--wait", type=float, default=5.0, help="wait up to this long for a subscriber (s)")
    add_verbosity_arguments(p)
    args = p.parse_args(argv)
    t_begin = time.perf_counter()
    setup_logging("airship-replay", args.verbose, args.quiet)
    try:
        if args.speed <= 0:
            raise AirshipFcError(f"--speed must be > 0, got {args.speed}")
        if not args.log.exists():
            raise LogError(f"{args.log}: no such file")
        if args.rerun:
            return _rerun(args)
        if args.mavlink:
            n, damage = replay_mavlink(args.log, args.mavlink, args.speed, args.start, args.end, args.quiet)
            if damage is not None:
                log.warning("%s; replayed the %d frames before it", damage, n)
                return 1
            return 0
        mcap = args.log.is_dir() or args.log.suffix.lower() == ".mcap"
        if mcap:
            samples = McapSamples(args.log, args.start, args.end)
        elif args.log.suffix.lower() == ".tlog":
            samples, damage = tlog_samples(args.log, args.vehicle_id)
        else:
            samples, damage = telemetry_samples(args.log)
        if not mcap and not samples:
            raise LogError(f"{args.log}: nothing to replay" + (f" ({damage})" if damage else ""))
        listen = args.zenoh_listen if args.zenoh_listen is not None else (
            [] if args.zenoh_connect else [DEFAULT_ENDPOINT])
        n = replay_zenoh(samples, args.speed, args.start, args.end, listen, args.zenoh_connect or (), args.quiet,
                         args.wait, t_begin)
        if mcap:
            damage = samples.damage
            if n == 0:
                raise LogError(f"{args.log}: nothing to replay in --start/--end" + (f" ({damage})" if damage else ""))
        if damage is not None:
            log.warning("%s; replayed the %d samples before it", damage, n)
            return 1
        return 0
    except AirshipFcError as exc:
        return fail("airship-replay", exc)


def _rerun(args) -> int:
    scenario = load_scenario(args.scenario) if args.scenario else None
    _, report = rerun_tlog(args.log, scenario, args.law, args.observer)
    print(json.dumps(report, indent=2))
    if report["damaged"]:
        log.warning("%s; compared the part before it", report["damaged"])
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
