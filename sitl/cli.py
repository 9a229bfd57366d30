"""``airship-sitl`` (``python -m sitl``): the command line of the SITL airship
(:class:`sitl.vehicle.SimVehicle`): its flags, their checks, its run until SIGINT/SIGTERM or
its duration, and the one-line summary it logs."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
import time
from pathlib import Path

from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.errors import AirshipFcError
from airship_fc.mavlink.signing import load_key, signing_counters
from airship_fc.mavlink.state import Home
from airship_fc.scenario import load_scenario
from sitl.streams import SENSOR_STREAMS, STREAMS
from sitl.vehicle import SimVehicle

log = logging.getLogger(__name__)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="airship-sitl", description="The simulated airship as a MAVLink vehicle.")
    add_verbosity_arguments(p)
    p.add_argument("--listen", default="udpin:127.0.0.1:14560", help="where the controller connects (udpin:HOST:PORT)")
    p.add_argument("--out", action="append", default=[], help="extra output for a GCS, e.g. udp:127.0.0.1:14550")
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (default: the paper's)")
    p.add_argument("--lockstep", action="store_true", help="advance only when the setpoint for the step arrives")
    p.add_argument("--speedup", type=float, default=1.0, help="real-time clock speed-up factor")
    p.add_argument("--rate", type=float, default=None,
                   help="control rate in Hz (default: the scenario's); physics keeps its multiple")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--sysid", type=int, default=1, help="vehicle system id (default 1)")
    p.add_argument("--component", type=int, default=158, choices=(1, 158),
                   help="158 (default): the airframe under the flight controller; 1: a vehicle with its own "
                        "autopilot, the control service its companion (component 191)")
    p.add_argument("--controller-sysid", type=int, default=None, help="accept setpoints only from this system id")
    p.add_argument("--telemetry-rate", type=float, default=10.0, help="ATTITUDE/LOCAL/GLOBAL_POSITION rate (Hz)")
    p.add_argument("--setpoint-timeout", type=float, default=0.5, help="zero wrench after this long without one (s)")
    p.add_argument("--home", default="47.397742,8.545594,0", help="lat,lon,alt of the local NED origin")
    p.add_argument("--streams", default=None,
                   help=f"comma-separated subset of: {', '.join(STREAMS)} (default: all); with the scenario's "
                        f"[sensors], of: {', '.join(SENSOR_STREAMS)} (default: sensors,sys_status)")
    p.add_argument("--noise", default=None,
                   help="sensor noise std: 12 comma-separated values (pos m, att rad, vel m/s, rates rad/s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--truth-log", default=None,
                   help="the ground truth: FILE.mcap written as it flies at --truth-rate (rotated, crash-safe), "
                        "or FILE.npz of every step written at exit")
    p.add_argument("--truth-rate", type=float, default=10.0, help="Hz of the .mcap truth log (default 10)")
    p.add_argument("--realtime-priority", type=int, default=None, metavar="N",
                   help="run the simulation loop at SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file: setpoints must then be signed with it")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    setup_logging("airship-sitl", args.verbose, args.quiet)
    try:
        scenario = load_scenario(args.scenario)
        if args.rate is not None:
            if not args.rate > 0:
                raise AirshipFcError(f"--rate must be > 0 Hz, got {args.rate}")
            scenario = scenario.with_overrides(control_rate_hz=args.rate, physics_rate_hz=args.rate * scenario.substeps)
        if args.speedup <= 0:
            raise AirshipFcError(f"--speedup must be > 0, got {args.speedup}")
        if not args.truth_rate > 0:
            raise AirshipFcError(f"--truth-rate must be > 0 Hz, got {args.truth_rate}")
        try:
            home = Home(*(float(v) for v in args.home.split(",")))
        except (TypeError, ValueError):
            raise AirshipFcError(f"--home must be lat,lon,alt, got {args.home!r}") from None
        noise = None
        if args.noise:
            noise = [float(v) for v in args.noise.split(",")]
            if len(noise) != 12:
                raise AirshipFcError(f"--noise needs 12 values, got {len(noise)}")
        vehicle = SimVehicle(scenario, args.listen, args.out, lockstep=args.lockstep, speedup=args.speedup,
                             system_id=args.sysid, controller_system_id=args.controller_sysid,
                             telemetry_rate_hz=args.telemetry_rate, setpoint_timeout_s=args.setpoint_timeout,
                             home=home, streams=None if args.streams is None else
                             [s for s in args.streams.split(",") if s], noise_std=noise,
                             seed=args.seed, duration_s=args.duration, truth_log=args.truth_log,
                             component_id=args.component,
                             truth_rate_hz=args.truth_rate,
                             realtime_priority=args.realtime_priority,
                             signing_key=load_key(args.signing_key) if args.signing_key else None)
        return asyncio.run(_serve(vehicle))
    except AirshipFcError as exc:  # PlantError too: the vehicle left the model's domain
        return fail("airship-sitl", exc)


async def _serve(vehicle: SimVehicle) -> int:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, vehicle.stop)
    t0 = time.monotonic()
    await vehicle.run()
    log.info("%d steps (%.2f s simulated) in %.2f s; setpoints applied %d, ignored %s, rejected frames %s, "
             "signing %s", vehicle.step, vehicle.step * vehicle.dt, time.monotonic() - t0, vehicle.setpoints.accepted,
             dict(vehicle.setpoints.ignored), dict(vehicle.endpoint.rejected), signing_counters(vehicle.endpoint.mav))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
