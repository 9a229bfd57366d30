"""The control service's MAVLink side: one endpoint towards the vehicle (plus ground-station
outputs), the vehicle identified by its heartbeat, its states decoded and validated, what is
addressed to this component handed to the microservice that serves it, and what the service
sends encoded.

Inbound, the link reports to one :class:`VehicleInbox` (what the vehicle said: a state, a
rejected state, a sensor output, air data, actuator positions, its type, its home); the
microservices (parameters, missions, commands, FTP) register with :meth:`VehicleLink.serve`
and get only frames addressed to this component from a listed command source (others are
counted, never answered). The service never touches a MAVLink message itself.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import Counter
from typing import Protocol

from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import (
    ALL_AXES_VALID,
    COMP_ID_AUTOPILOT,
    COMP_ID_ONBOARD_COMPUTER,
    NON_VEHICLE_TYPES,
    Mode,
)
from airship_fc.mavlink.link import MavlinkEndpoint, mavlink
from airship_fc.mavlink.signing import load_key, signing_counters
from airship_fc.mavlink.state import Home, StateAssembler, VehicleState, sensor_output
from airship_fc.service.config import ServiceConfig
from airship_fc.service.ground_queue import GroundQueue

#: the messages the state assembler can use
STATE_MESSAGES = frozenset({"AIRSHIP_STATE", "ODOMETRY", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"})


class VehicleInbox(Protocol):
    """What the vehicle said, as the link decoded it."""

    def state(self, state: VehicleState) -> None: ...
    def state_rejected(self) -> None: ...
    def output(self, measurement, now_s: float) -> None: ...
    def sim_step(self, step: int, outputs: int, now_s: float) -> None: ...
    def air_data(self, time_ms: int, velocity_frd: list) -> None: ...
    def actuator_status(self, positions: list, time_usec: int) -> None: ...
    def vehicle_type(self, mav_type: int) -> None: ...
    def vehicle_home(self, home: Home) -> None: ...


class VehicleLink:
    """``inbox`` gets what the vehicle says; with ``estimating`` (the service estimates its state
    from sensor outputs) ATTITUDE and LOCAL_POSITION_NED are decoded as outputs instead, and the
    vehicle's own state messages are not used (counted in ``not_used``)."""

    def __init__(self, config: ServiceConfig, assembler: StateAssembler, inbox: VehicleInbox, estimating: bool):
        self.config = config
        self.assembler = assembler
        self.inbox = inbox
        self.estimating = estimating
        key = load_key(config.signing_key_file) if config.signing_key_file else None
        #: the service's component: fixed by the configuration, else (auto) the autopilot's until
        #: the vehicle shows an autopilot of its own on component 1 (then the companion's)
        self.component_fixed = config.component_id is not None
        self.endpoint = MavlinkEndpoint(config.connection, config.system_id,
                                        config.component_id if self.component_fixed else COMP_ID_AUTOPILOT,
                                        on_message=self._on_message, outputs=tuple(config.outputs), tlog=config.tlog,
                                        signing_key=key, accept_unsigned_telemetry=config.accept_unsigned_telemetry)
        self.vehicle_system_id = config.vehicle_system_id
        self.vehicle_component_id = COMP_ID_AUTOPILOT
        self.vehicle_type: int | None = None
        self.heard = asyncio.Event()  # the vehicle's heartbeat or a valid state arrived
        self.rejected: Counter = Counter()  # what this side refused (wrong system, unlisted command source)
        self.not_used: Counter = Counter()  # vehicle state messages while estimating from outputs
        self._services: dict[str, object] = {}  # message name -> the microservice handling it
        self.ground = GroundQueue(self.endpoint.count_internal_error)  # what is for them, queued

    @property
    def component_id(self) -> int:
        """The component the service is (1: the autopilot; 191: a companion)."""
        return self.endpoint.mav.srcComponent

    @property
    def role(self) -> str:
        return "autopilot" if self.component_id == COMP_ID_AUTOPILOT else "companion"

    def serve(self, names, service) -> None:
        """Hand the messages ``names`` addressed to this component to ``service.handle(msg, now_s)``."""
        for name in names:
            self._services[name] = service

    @property
    def send(self):
        return self.endpoint.send

    # -- receiving -------------------------------------------------------------------------
    def _on_message(self, msg, addr) -> None:
        name = msg.get_type()
        src = msg.get_srcSystem()
        if name == "HEARTBEAT":
            self._on_heartbeat(msg, src)
            return
        service = self._services.get(name)
        if service is not None:
            if self._for_us_from_allowed(msg):
                self.ground.put(service, msg)  # behind the vehicle's states (ground_queue.py)
            return
        if name == "HOME_POSITION":
            if src == self.vehicle_system_id and msg.get_srcComponent() == self.vehicle_component_id:
                self._on_vehicle_home(msg)
            return
        if name not in STATE_MESSAGES and name not in ("AIRSHIP_SIM_STEP", "AIRSHIP_AIR_DATA", "ACTUATOR_OUTPUT_STATUS"):
            return
        if self.vehicle_system_id is not None and src != self.vehicle_system_id:
            self.rejected["wrong_system"] += 1
            return
        if name == "AIRSHIP_AIR_DATA":
            v = [float(a) for a in msg.velocity_frd]
            if not all(math.isfinite(a) and abs(a) < 200.0 for a in v):
                self.rejected["air_data_implausible"] += 1
                return
            self.inbox.air_data(int(msg.time_boot_ms), v)
        elif name == "ACTUATOR_OUTPUT_STATUS":
            n = bin(msg.active).count("1")
            p = [float(a) for a in msg.actuator[:n]]
            if not all(math.isfinite(a) for a in p):
                self.rejected["actuator_status_non_finite"] += 1
                return
            self.inbox.actuator_status(p, int(msg.time_usec))
        elif self.estimating:
            self._on_sensor_message(msg, name)
        else:
            before = self.assembler.rejected_total
            state = self.assembler.feed(msg, time.monotonic())
            if self.assembler.rejected_total > before:
                self.inbox.state_rejected()
            elif state is not None:
                self.heard.set()
                self.inbox.state(state)

    def _on_heartbeat(self, msg, src: int) -> None:
        if self.vehicle_system_id is None and msg.type not in NON_VEHICLE_TYPES:
            self.vehicle_system_id = src
            self.vehicle_component_id = msg.get_srcComponent()
            if (not self.component_fixed and src == self.config.system_id and msg.get_srcComponent() == COMP_ID_AUTOPILOT
                    and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID):
                # the vehicle has an autopilot of its own on component 1: be its companion
                self.endpoint.mav.srcComponent = COMP_ID_ONBOARD_COMPUTER
        if src == self.vehicle_system_id:
            if self.vehicle_type is None and msg.type not in NON_VEHICLE_TYPES:
                self.vehicle_type = msg.type
                self.inbox.vehicle_type(msg.type)
            self.heard.set()

    def _on_sensor_message(self, msg, name: str) -> None:
        now = time.monotonic()
        if name == "AIRSHIP_SIM_STEP":
            self.heard.set()
            self.inbox.sim_step(int(msg.step), int(msg.outputs), now)
            return
        try:
            m = sensor_output(msg)
        except ValueError as exc:  # non-finite or implausible: counted by reason, never used
            self.rejected[str(exc)] += 1
            self.inbox.state_rejected()
            return
        if m is None:
            self.not_used[name] += 1
            return
        self.heard.set()
        self.inbox.output(m, now)

    def _on_vehicle_home(self, msg) -> None:
        lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        if (lat, lon) == (0.0, 0.0) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.rejected["home_position_invalid"] += 1
            return
        self.inbox.vehicle_home(Home(lat, lon, alt))

    def _for_us_from_allowed(self, msg) -> bool:
        """Addressed to this component (or to all), from a listed command source (else counted and
        answered with a denial: :func:`messages.denial`); no list: any sender."""
        cfg = self.config
        if msg.target_system not in (0, cfg.system_id) or msg.target_component not in (0, self.component_id):
            return False  # for another system or component
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if cfg.command_sources and not any(s == src[0] and c in (0, src[1]) for s, c in cfg.command_sources):
            self.rejected["command_from_unlisted_source"] += 1
            answer = messages.denial(msg)  # told it is refused, and why (not left to time out)
            if answer is not None:
                self.endpoint.send(answer)
            return False
        return True

    # -- sending ---------------------------------------------------------------------------
    def send_setpoint(self, step: int, dt_s: float, wrench_body, valid_mask: int = ALL_AXES_VALID):
        msg = messages.wrench_setpoint(step, dt_s, self.vehicle_system_id or 0, self.vehicle_component_id,
                                       wrench_body, valid_mask)
        self.endpoint.send(msg)
        return msg

    def send_actuator_setpoint(self, step: int, dt_s: float, commands, unmet_mask: int = 0):
        msg = messages.actuator_setpoint(step, dt_s, self.vehicle_system_id or 0, self.vehicle_component_id,
                                         commands, unmet_mask)
        self.endpoint.send(msg)
        return msg

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.endpoint.send(messages.statustext(text, severity))

    def send_heartbeat(self, mode: Mode, armed: bool = True, returning: bool = False) -> None:
        self.endpoint.send(messages.service_heartbeat(mode, armed, returning))

    # -- counters --------------------------------------------------------------------------
    def rejected_by_reason(self) -> dict:
        """Everything rejected on the way in, by reason: bad frames (endpoint), frames from the
        wrong sender or of unknown parameters (here and the microservices), states that failed
        validation (assembler)."""
        out = Counter(self.endpoint.rejected)
        out.update(self.rejected)
        for service in set(self._services.values()):
            out.update(getattr(service, "unanswered", {}))
        out.update(self.assembler.rejected)
        if self.ground.dropped:
            out["ground_queue_full"] += sum(self.ground.dropped.values())
        return dict(out)

    @property
    def frames_rejected(self) -> int:
        return sum(self.rejected_by_reason().values())

    def report(self) -> dict:
        ep = self.endpoint
        return {"component": self.component_id, "role": self.role,
                "frames_received_by_type": dict(sorted(ep.received.items())),
                "frames_rejected": self.frames_rejected, "rejected_by_reason": self.rejected_by_reason(),
                "unknown_messages": sum(ep.unknown.values()),  # well-formed, of ids this dialect lacks
                "signing": signing_counters(ep.mav), "vehicle_state_messages_not_used": dict(self.not_used),
                "ground_requests": self.ground.report()}
