"""The command-line flags of ``airship-fc run`` and how they override ``--config FILE``."""

from __future__ import annotations

import argparse
import dataclasses

from airship_fc.core.laws import LAWS
from airship_fc.core.observers import OBSERVERS
from airship_fc.errors import ConfigError
from airship_fc.service.config import ServiceConfig, load_config

#: flag destination -> ServiceConfig field, for the flags that set one field as given
_DIRECT = {"connect": "connection", "scenario": "scenario", "law": "law", "observer": "observer", "rate": "rate_hz",
           "mode": "mode", "lockstep": "lockstep", "failsafe_periods": "failsafe_periods", "duration": "duration_s",
           "tlog": "tlog", "record": "record", "connect_timeout": "connect_timeout_s",
           "vehicle_sysid": "vehicle_system_id", "realtime_priority": "realtime_priority",
           "signing_key": "signing_key_file", "setpoint": "setpoint", "allow_non_airship": "allow_non_airship",
           "params": "params_file", "state_filter": "state_filter"}
_TELEMETRY = {"zenoh_listen": "listen", "zenoh_connect": "connect", "vehicle_id": "vehicle_id",
              "telemetry_log": "log", "log_mavlink": "log_mavlink"}


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", default=None, help="vehicle MAVLink URL (default udpout:127.0.0.1:14560)")
    p.add_argument("--out", action="append", default=None,
                   help="ground-station output, e.g. udp:127.0.0.1:14551 (repeatable); it may send commands")
    p.add_argument("--config", default=None, help="TOML file with a [service] table")
    p.add_argument("--scenario", default=None, help="scenario TOML: trajectory, bounds, gains (default: paper)")
    p.add_argument("--law", "--controller", dest="law", choices=sorted(LAWS), default=None)
    p.add_argument("--observer", choices=sorted(OBSERVERS), default=None)
    p.add_argument("--rate", type=float, default=None, help="control rate in Hz (default: the scenario's)")
    p.add_argument("--mode", choices=("standby", "tracking", "loiter"), default=None, help="mode at start (default tracking)")
    p.add_argument("--lockstep", action="store_true", default=None, help="follow the vehicle's lockstep clock")
    p.add_argument("--setpoint", choices=("actuators", "wrench"), default=None,
                   help="with actuators: send the allocation's commands (default) or the law's wrench")
    p.add_argument("--sitl", action="store_true",
                   help="also start the built-in SITL airship (airship-sitl) on the --connect port")
    p.add_argument("--failsafe-periods", type=int, default=None)
    p.add_argument("--state-filter", choices=("auto", "ekf", "off"), default=None,
                   help="filter a vehicle's state stream (no [sensors]): auto (when it is noisy; default), ekf, off")
    p.add_argument("--duration", type=float, default=None, help="stop after this many control periods' time (s)")
    p.add_argument("--tlog", default=None, help="write all MAVLink traffic here")
    p.add_argument("--record", default=None, help="write the flight record (.npz) here at exit")
    p.add_argument("--home", default=None, help="lat,lon,alt of the local NED origin for GLOBAL_POSITION_INT")
    p.add_argument("--connect-timeout", type=float, default=None, help="give up if no vehicle is heard (s, 10)")
    p.add_argument("--vehicle-sysid", type=int, default=None, help="the vehicle's system id (default: first heard)")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="parameters set over MAVLink persist here (NAME VALUE lines), loaded at start")
    p.add_argument("--disarmed", action="store_true",
                   help="start disarmed: a ground station arms it (MAV_CMD_COMPONENT_ARM_DISARM, after the checks)")
    p.add_argument("--allow-non-airship", action="store_true", default=None,
                   help="control a vehicle whose HEARTBEAT type is not an airship (refused by default)")
    p.add_argument("--realtime-priority", type=int, default=None, metavar="N",
                   help="run the control loop at SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (32 bytes, 64 hex digits or a passphrase; mode 600)")
    p.add_argument("--command-source", action="append", default=None, metavar="SYS[/COMP]",
                   help="who may send commands, parameters and missions (repeatable; default: anyone; "
                        "others are answered DENIED and counted)")
    p.add_argument("--zenoh-listen", action="append", default=None,
                   help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447; repeatable)")
    p.add_argument("--zenoh-connect", action="append", default=None, help="Zenoh endpoint to connect to (repeatable)")
    p.add_argument("--vehicle-id", default=None, help="telemetry key chunk: airship/<vehicle-id>/... (default 1)")
    p.add_argument("--log", "--telemetry-log", dest="telemetry_log", default=None, metavar="FILE.mcap",
                   help="write the flight log here (MCAP: telemetry, MAVLink frames, events; rotated as "
                        "FILE.0001.mcap ...; docs/telemetry.md)")
    p.add_argument("--log-mavlink", choices=("all", "streams", "off"), default=None,
                   help="the MAVLink frames in the log: every one (as a tlog), all but the periodic streams "
                        "(kept one every 5 s; the default) or none")
    p.add_argument("--no-telemetry", action="store_true", help="no Zenoh session at all")


def config_from_args(args) -> ServiceConfig:
    """``--config FILE`` (or the defaults) with every flag given on the command line applied."""
    cfg = load_config(args.config)
    changes = {name: getattr(args, flag) for flag, name in _DIRECT.items() if getattr(args, flag) is not None}
    if args.out:
        changes["outputs"] = tuple(args.out)
    if args.command_source:
        try:
            changes["command_sources"] = tuple(tuple(int(v) for v in (s.split("/") + ["0"])[:2])
                                               for s in args.command_source)
        except ValueError:
            raise ConfigError(f"--command-source must be SYS or SYS/COMP, got {args.command_source!r}") from None
    tel = {name: getattr(args, flag) for flag, name in _TELEMETRY.items() if getattr(args, flag) is not None}
    tel = {k: tuple(v) if isinstance(v, list) else v for k, v in tel.items()}
    if args.no_telemetry:
        tel["enabled"] = False
    if args.disarmed:
        changes["arm_at_start"] = False
    if tel:
        changes["telemetry"] = dataclasses.replace(cfg.telemetry, **tel)
    if args.home:
        try:
            changes["home"] = tuple(float(v) for v in args.home.split(","))
        except ValueError:
            raise ConfigError(f"--home must be lat,lon,alt, got {args.home!r}") from None
    return dataclasses.replace(cfg, **changes)
