"""``airship-foxglove``: the live bridge from the Zenoh telemetry to Foxglove (docs/telemetry.md "Foxglove").

Subscribes to ``airship/**`` (the service's telemetry, or ``airship-replay`` of a log) and
serves it on Foxglove's WebSocket protocol (``foxglove-sdk``) at ``ws://127.0.0.1:8765``:
open Foxglove, "Open connection", Foxglove WebSocket, that address.

Channels, per vehicle ``<v>``:

- ``airship/<v>/<topic>`` every telemetry topic exactly as published (JSON, with the topic's
  JSON Schema, the same as in the MCAP log), so Plot, Raw Messages and State Transitions panels
  read any field (``/airship/1/errors.normalized_error_max``);
- ``airship/<v>/pose`` and ``airship/<v>/reference_pose`` (``foxglove.PoseInFrame``),
  ``airship/<v>/path`` (``foxglove.PosesInFrame``, the last ``--trail`` poses) in frame
  ``ned``, and ``airship/<v>/tf`` (``foxglove.FrameTransforms``: ``world`` → ``ned`` → ``base_link``
  = body FRD) for the 3-D panel. ``world`` is east-north-up, so the 3-D panel shows the
  airship above its ground track, the right way up.

Log times are the samples' step clock (``t_s``) on the wall-clock epoch of the first sample,
so a replayed flight plays at its own pace. The bridge never sends anything to the vehicle.
A channel appears with a vehicle's first sample of it; foxglove-sdk advertises it a moment
before a subscription to it is accepted (seen beside a CPU hog: "Unknown channel ID"), and a
client asks again, as Foxglove does.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import math
import signal
import sys
import threading
import time
from collections import deque

from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.core.kinematics import euler_to_quaternion
from airship_fc.errors import AirshipFcError
from airship_fc.telemetry.schema import FIELDS, json_schema
from airship_fc.telemetry.zenoh_bus import DEFAULT_ENDPOINT, open_session, subscribe

log = logging.getLogger(__name__)

#: world (x east, y north, z up) -> ned: the rotation taking NED coordinates to ENU (180° about (1, 1, 0)/√2)
NED_IN_WORLD = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)  # (w, x, y, z)


class Bridge:
    """Zenoh samples in, Foxglove channels out (created on a vehicle's first sample of each)."""

    def __init__(self, server, trail: int = 600):
        import foxglove
        from foxglove import channels

        self._fg, self._ch = foxglove, channels
        self.server = server
        self.trail = trail
        self.channels: dict[str, object] = {}
        self.paths: dict[str, deque] = {}
        self.received = 0
        self.rejected = 0
        self.errors = 0
        self._said: set = set()
        self._epoch: dict[str, int] = {}
        self._lock = threading.Lock()

    def _channel(self, name: str, make):
        ch = self.channels.get(name)
        if ch is None:
            ch = self.channels[name] = make()
        return ch

    def _json_channel(self, key: str, topic: str):
        schema = json_schema(topic)
        return self._fg.Channel(key, message_encoding="json", schema=self._fg.Schema(
            name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()))

    def _time_ns(self, vid: str, p: dict) -> int:
        """The sample's step clock on the epoch of the vehicle's first sample."""
        t = p.get("t_s")
        if t is None:
            return time.time_ns()
        epoch = self._epoch.setdefault(vid, time.time_ns() - round(t * 1e9))
        return epoch + round(t * 1e9)

    def on_sample(self, key: str, payload: bytes, _rx: float = 0.0) -> None:
        with self._lock:
            try:
                self._on_sample(key, payload)
            except Exception as exc:  # a bug here must not stop the bridge: counted, said once per kind
                self.errors += 1
                kind = type(exc).__name__
                if kind not in self._said:
                    self._said.add(kind)
                    log.error("bridging %s failed (%d so far): %s", key, self.errors, exc, exc_info=exc)

    def _on_sample(self, key: str, payload: bytes) -> None:
        parts = key.split("/")
        try:
            p = json.loads(payload)
            topic = p["topic"]
        except (ValueError, KeyError, TypeError):
            self.rejected += 1
            log.warning("%s: not a telemetry sample (rejected, %d so far)", key, self.rejected)
            return
        if len(parts) != 3 or topic not in FIELDS or parts[2] != topic:
            self.rejected += 1
            return
        vid = parts[1]
        self.received += 1
        t_ns = self._time_ns(vid, p)
        ch = self._channel(key, lambda: self._json_channel(key, topic))
        ch.log(payload, log_time=t_ns)
        if topic == "state":
            self._state(vid, p, t_ns)
        elif topic == "reference":
            pose = self._pose(p["position_ned_m"], p["attitude_rad"])
            if pose is not None:
                self._channel(f"airship/{vid}/reference_pose", lambda: self._ch.PoseInFrameChannel(
                    f"airship/{vid}/reference_pose")).log(self._in_frame(pose, t_ns), log_time=t_ns)

    def _pose(self, position, attitude):
        """A foxglove Pose (position NED m, orientation body FRD in NED), or None in a gap."""
        m = self._fg.messages
        if any(v is None for v in (*position, *attitude)):
            return None
        w, x, y, z = euler_to_quaternion(*attitude)
        return m.Pose(position=m.Vector3(x=position[0], y=position[1], z=position[2]),
                      orientation=m.Quaternion(x=x, y=y, z=z, w=w))

    def _in_frame(self, pose, t_ns):
        m = self._fg.messages
        return m.PoseInFrame(timestamp=m.Timestamp(sec=t_ns // 10**9, nsec=t_ns % 10**9), frame_id="ned", pose=pose)

    def _state(self, vid: str, p: dict, t_ns: int) -> None:
        m = self._fg.messages
        pose = self._pose(p["position_ned_m"], p["attitude_rad"])
        if pose is None:  # a gap (no position fix): nothing to draw
            return
        self._channel(f"airship/{vid}/pose", lambda: self._ch.PoseInFrameChannel(f"airship/{vid}/pose")).log(
            self._in_frame(pose, t_ns), log_time=t_ns)
        trail = self.paths.setdefault(vid, deque(maxlen=self.trail))
        trail.append(pose)
        stamp = m.Timestamp(sec=t_ns // 10**9, nsec=t_ns % 10**9)
        self._channel(f"airship/{vid}/path", lambda: self._ch.PosesInFrameChannel(f"airship/{vid}/path")).log(
            m.PosesInFrame(timestamp=stamp, frame_id="ned", poses=list(trail)), log_time=t_ns)
        wq, q = NED_IN_WORLD, euler_to_quaternion(*p["attitude_rad"])
        tf = m.FrameTransforms(transforms=[
            m.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id="ned",
                             translation=m.Vector3(x=0.0, y=0.0, z=0.0),
                             rotation=m.Quaternion(x=wq[1], y=wq[2], z=wq[3], w=wq[0])),
            m.FrameTransform(timestamp=stamp, parent_frame_id="ned", child_frame_id=f"base_link_{vid}",
                             translation=m.Vector3(x=p["position_ned_m"][0], y=p["position_ned_m"][1],
                                                   z=p["position_ned_m"][2]),
                             rotation=m.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]))])
        self._channel(f"airship/{vid}/tf", lambda: self._ch.FrameTransformsChannel(f"airship/{vid}/tf")).log(
            tf, log_time=t_ns)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="airship-foxglove", description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="address the WebSocket server binds (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0: any free port)")
    p.add_argument("--zenoh-connect", action="append", default=None,
                   help=f"Zenoh endpoint of the service (default {DEFAULT_ENDPOINT}; repeatable)")
    p.add_argument("--zenoh-listen", action="append", default=None, help="Zenoh endpoint to listen on")
    p.add_argument("--key", default="airship/**", help="key expression to bridge (default airship/**)")
    p.add_argument("--trail", type=int, default=600, help="poses in the 3-D path (default 600)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    add_verbosity_arguments(p)
    args = p.parse_args(argv)
    setup_logging("airship-foxglove", args.verbose, args.quiet)
    if hasattr(signal, "SIGUSR1"):  # `kill -USR1`: every thread's Python stack on stderr (a hang, diagnosed)
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        import foxglove
    except ImportError:
        return fail("airship-foxglove", AirshipFcError(
            "the Foxglove bridge needs foxglove-sdk: pip install 'airship_fc[foxglove]'"))
    try:
        connect = args.zenoh_connect if args.zenoh_connect is not None else (
            [] if args.zenoh_listen else [DEFAULT_ENDPOINT])
        session = open_session("peer", args.zenoh_listen or (), connect)
        try:
            server = foxglove.start_server(name="airship_fc", host=args.host, port=args.port)
        except Exception as exc:  # a busy port, a bad address
            session.close()
            raise AirshipFcError(f"cannot serve Foxglove's WebSocket on {args.host}:{args.port}: {exc}") from None
        bridge = Bridge(server, args.trail)
        sub = subscribe(session, args.key, bridge.on_sample)
        # the line a user (and the tests) wait for: where to point Foxglove
        print(f"airship-foxglove: serving ws://{args.host}:{server.port} (Zenoh {args.key} via "
              f"{connect or args.zenoh_listen})", file=sys.stderr, flush=True)
        t_end = None if args.duration is None else time.monotonic() + args.duration
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            sub.undeclare()
            session.close()
            server.stop()
        log.info("bridged %d samples (%d rejected, %d failed)", bridge.received, bridge.rejected, bridge.errors)
        return 0
    except AirshipFcError as exc:
        return fail("airship-foxglove", exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
