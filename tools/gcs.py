"""``airship-gcs``: a ground-station monitor over Zenoh.

Subscribes to ``airship/**`` (or ``--key``) and shows, per vehicle, a live terminal dashboard:
errors against their bounds (bars and sparklines of |e|/ϖ), wrench, disturbance estimate,
mode, link health and loop timing. ``--json`` prints one JSON line per sample instead (for
scripts; ``--count N`` exits after N samples); ``--record FILE`` writes what it hears as a
MCAP log (stamped with when it heard each sample). It may start before or after the vehicle,
and says so when nothing is heard.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
import time
from collections import defaultdict, deque

from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.errors import AirshipFcError
from airship_fc.telemetry.mcap_log import LogFileError, LogWriter
from airship_fc.telemetry.schema import FIELDS, json_schema
from airship_fc.telemetry.zenoh_bus import DEFAULT_ENDPOINT, open_session, subscribe

log = logging.getLogger(__name__)

SPARK = "▁▂▃▄▅▆▇█"
COMPONENTS = ("north", "east", "down", "roll", "pitch", "yaw")


def sparkline(values, decades: float = 4.0) -> str:
    """|e|/ϖ history on a log scale: ▁ = 10^-decades or less, █ = 1 (the bound)."""
    out = []
    for v in values:
        if v is None or not v > 0:
            out.append(" " if v is None else SPARK[0])
            continue
        f = (math.log10(min(v, 1.0)) + decades) / decades
        out.append(SPARK[int(min(max(f, 0.0), 0.999) * len(SPARK))])
    return "".join(out)


def bar(fraction: float, width: int = 20) -> str:
    f = min(max(fraction, 0.0), 1.0)
    n = int(round(f * width))
    return "[" + "#" * n + "." * (width - n) + "]" + ("!" if fraction >= 1.0 else " ")


class Vehicle:
    def __init__(self, vid: str):
        self.vid = vid
        self.latest: dict[str, dict] = {}
        self.history = [deque(maxlen=40) for _ in range(6)]
        self.last_rx = 0.0
        self.events: deque = deque(maxlen=4)
        self.samples = 0


def _fmt(v, unit="", nd=3):
    if v is None:
        return "—"
    return f"{v:.{nd}g}{unit}"


def render(vehicles: dict, endpoint: str, started: float) -> str:
    now = time.time()
    lines = [f"airship_fc ground station — zenoh {endpoint} — {time.strftime('%H:%M:%S')} — "
             f"{len(vehicles)} vehicle(s)", ""]
    if not vehicles:
        lines.append(f"  nothing heard on airship/** for {now - started:.0f} s "
                     "(is a service running with telemetry on this endpoint?)")
    for vid in sorted(vehicles):
        v = vehicles[vid]
        st = v.latest.get("status", {})
        age = now - v.last_rx
        link = "LIVE" if age < 2.0 else f"SILENT for {age:.0f} s"
        lines.append(f"vehicle {vid}  [{link}]  mode {str(st.get('mode', '?')).upper()}  law {st.get('law', '?')}/"
                     f"{st.get('observer', '?')}  failsafe {','.join(st.get('failsafe_flags') or []) or '-'}")
        lines.append(f"  state {st.get('state_source')} age {_fmt(st.get('state_age_s'), ' s')}   frames rx "
                     f"{st.get('frames_received')} rejected {st.get('frames_rejected')}   telemetry dropped "
                     f"{st.get('telemetry_dropped')}")
        lines.append(f"  loop {_fmt(st.get('control_rate_hz'), ' Hz')}{' lockstep' if st.get('lockstep') else ''}  "
                     f"periods {st.get('periods')}  overruns {st.get('overruns')}  jitter p99 "
                     f"{_fmt(st.get('period_jitter_p99_ms'), ' ms')}  compute p99 {_fmt(st.get('compute_p99_ms'), ' ms')}")
        er = v.latest.get("errors")
        if er:
            lines.append(f"  errors vs bounds (t = {er['t_s']:.2f} s)                          |e|/ϖ   "
                         "history (log scale, █ = bound)")
            e = er["position_error_ned_m"] + er["attitude_error_rad"]
            w = er["position_bound_m"] + er["attitude_bound_rad"]
            for i, name in enumerate(COMPONENTS):
                unit = "m" if i < 3 else "rad"
                ne = er["normalized_error"][i]
                lines.append(f"    {name:5s} {e[i]:+10.4g} {unit:3s} / {w[i]:9.4g}  {bar(ne)} {ne:6.3f}  "
                             f"{sparkline(v.history[i])}")
        wr = v.latest.get("wrench")
        if wr:
            lines.append("  wrench  F " + " ".join(f"{x:+10.3e}" for x in wr["force_frd_n"]) + " N   M " +
                         " ".join(f"{x:+10.3e}" for x in wr["torque_frd_n_m"]) + " N·m")
        ob = v.latest.get("observer")
        if ob:
            lines.append("  δ̂       F " + " ".join(f"{x:+10.3e}" for x in ob["disturbance_force_frd_n"]) + " N   M " +
                         " ".join(f"{x:+10.3e}" for x in ob["disturbance_torque_frd_n_m"]) + " N·m")
        sp = v.latest.get("state")
        if sp:
            p, a = sp["position_ned_m"], sp["attitude_rad"]
            lines.append(f"  position NED {p[0]:.1f} {p[1]:.1f} {p[2]:.1f} m   attitude "
                         f"{a[0]:+.4f} {a[1]:+.4f} {a[2]:+.4f} rad")
        for ev in v.events:
            when = "before the first period" if ev["t_s"] is None else f"t = {ev['t_s']:.2f} s"
            lines.append(f"  event {when}: {ev['event']} — {ev['detail']}")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="airship-gcs", description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", action="append", default=None,
                   help=f"Zenoh endpoint of a vehicle or router (default {DEFAULT_ENDPOINT}; repeatable)")
    p.add_argument("--listen", action="append", default=None, help="also listen on this Zenoh endpoint")
    p.add_argument("--mode", choices=("peer", "client"), default="peer")
    p.add_argument("--key", default="airship/**", help="key expression (default airship/**)")
    p.add_argument("--json", action="store_true", help="one JSON line per sample on stdout")
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help="write the samples heard to this MCAP log (rotated as the service's)")
    p.add_argument("--duration", type=float, default=None, help="exit after this many seconds")
    p.add_argument("--count", type=int, default=None, metavar="N", help="exit after N samples")
    p.add_argument("--silence-warning", type=float, default=3.0, help="say so after this long without samples (s)")
    add_verbosity_arguments(p)
    args = p.parse_args(argv)
    setup_logging("airship-gcs", args.verbose, args.quiet)
    connect = args.connect if args.connect is not None else [DEFAULT_ENDPOINT]
    try:
        if args.count is not None and args.count < 1:
            raise AirshipFcError(f"--count must be >= 1, got {args.count}")
        recorder = None if args.record is None else LogWriter(args.record, 10_000_000, metadata={
            "writer": "airship-gcs", "clock": "receive time"})
        session = open_session(args.mode, args.listen or (), connect)
    except (AirshipFcError, LogFileError) as exc:
        return fail("airship-gcs", exc)
    vehicles: dict[str, Vehicle] = {}
    lock = threading.Lock()
    enough = threading.Event()  # --count samples heard
    counts = defaultdict(int)
    out = sys.stdout

    def on_sample(key_expr: str, data: bytes, t_rx: float) -> None:
        try:
            payload = json.loads(data)
        except ValueError:
            counts["undecodable"] += 1
            return
        vid = str(payload.get("vehicle_id", key_expr.split("/")[1] if "/" in key_expr else "?"))
        with lock:
            if enough.is_set():
                return  # --count reached: the rest is not ours to print
            counts["samples"] += 1
            if args.count is not None and counts["samples"] >= args.count:
                enough.set()
            if args.json:
                out.write(json.dumps({"key": key_expr, "rx_unix_s": t_rx, "payload": payload}) + "\n")
                out.flush()
            topic = payload.get("topic")
            if recorder is not None and topic in FIELDS:  # stamped with when it was heard
                t_ns = int(t_rx * 1e9)
                recorder.write(key_expr, t_ns, data, t_ns, schema=json_schema(topic))
            v = vehicles.setdefault(vid, Vehicle(vid))
            v.samples += 1
            v.last_rx = t_rx
            topic = payload.get("topic")
            v.latest[topic] = payload
            if topic == "errors":
                for i, ne in enumerate(payload.get("normalized_error", [])):
                    v.history[i].append(ne)
            elif topic == "events":
                v.events.append(payload)

    sub = subscribe(session, args.key, on_sample)
    started = time.time()
    last_warn = started
    last_snapshot = 0.0
    endpoint = ", ".join(connect)
    interactive = not args.json and out.isatty()
    try:
        while (args.duration is None or time.time() - started < args.duration) and not enough.wait(0.2):
            now = time.time()
            with lock:
                newest = max((v.last_rx for v in vehicles.values()), default=0.0)
                if now - max(newest, started) > args.silence_warning and now - last_warn > args.silence_warning:
                    last_warn = now
                    log.warning("nothing heard on %s via %s for %.1f s", args.key, endpoint, now - max(newest, started))
                if not args.json:
                    screen = render(vehicles, endpoint, started)
                    if interactive:
                        out.write("\x1b[H\x1b[2J" + screen + "\n")
                    elif now - last_snapshot >= 2.0:  # not a terminal: a snapshot every 2 s
                        last_snapshot = now
                        out.write(screen + "\n")
                    out.flush()
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()
        if recorder is not None:
            with lock:
                recorder.close()
        if not args.json and not interactive:
            with lock:
                out.write(render(vehicles, endpoint, started) + "\n")
                out.flush()
    log.info("%d samples from %d vehicle(s)", counts["samples"], len(vehicles))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
