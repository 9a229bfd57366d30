"""Telemetry samples: key expressions and the versioned JSON schema, the single definition that
the payload builders (``payloads``), the documentation and the tests are written against.

Key expressions: ``airship/<vehicle_id>/<topic>`` with topic one of :data:`TOPICS`.
Every payload is a JSON object with ``schema`` = :data:`SCHEMA`, ``topic``, ``vehicle_id``,
``seq`` (per topic), ``step`` (control step), ``t_s`` (controller time: reference-trajectory
time, s), ``wall_time_unix_s`` (when the service produced it), plus the topic's fields, whose
names carry frame and unit (docs/telemetry.md lists them).
"""

from __future__ import annotations

SCHEMA = "airship_fc.telemetry/1"
TOPICS = ("state", "reference", "errors", "observer", "wrench", "status", "events")
KEY_PREFIX = "airship"

#: The fields of each topic beyond the common ones (name -> description with unit); the
#: documentation and the tests are written against this table.
FIELDS: dict[str, dict[str, str]] = {
    "state": {
        "position_ned_m": "[north, east, down] m, local NED",
        "attitude_rad": "[roll, pitch, yaw] rad, ZYX",
        "velocity_frd_m_s": "[u, v, w] m/s, body FRD",
        "rates_frd_rad_s": "[p, q, r] rad/s, body FRD",
        "source": "MAVLink source of the state",
    },
    "reference": {
        "position_ned_m": "[north, east, down] m",
        "attitude_rad": "[roll, pitch, yaw] rad",
        "velocity_ned_m_s": "d/dt position, m/s NED",
        "attitude_rate_rad_s": "d/dt attitude, rad/s",
    },
    "errors": {
        "position_error_ned_m": "e1[0:3], m",
        "attitude_error_rad": "e1[3:6], rad (wrapped)",
        "position_bound_m": "ϖ[0:3], m",
        "attitude_bound_rad": "ϖ[3:6], rad",
        "normalized_error": "|e1_i|/ϖ_i, 6 values (< 1 inside the bound)",
        "normalized_error_max": "max of normalized_error",
        "violation": "true when max ≥ 0.999",
    },
    "observer": {
        "observer": "FTSDO variant",
        "disturbance_force_frd_n": "estimated disturbance force, N, body FRD",
        "disturbance_torque_frd_n_m": "estimated disturbance torque, N·m, body FRD",
    },
    "wrench": {
        "force_frd_n": "commanded force, N, body FRD",
        "torque_frd_n_m": "commanded torque, N·m, body FRD",
        "valid_mask": "bit i: component i valid",
        "saturated_axes": "axes the actuator limits cut (fx fy fz mx my mz); the wrench is the applied one",
    },
    "status": {
        "mode": "standby | tracking | failsafe",
        "failsafe_flags": "list of active reasons",
        "law": "control law",
        "observer": "FTSDO variant",
        "lockstep": "bool",
        "control_rate_hz": "Hz",
        "periods": "control periods run",
        "overruns": "deadlines missed",
        "period_jitter_p99_ms": "last 10 s, ms (null in lockstep)",
        "compute_p99_ms": "last 10 s, ms",
        "state_source": "best MAVLink state source",
        "state_age_s": "age of the newest valid state, s",
        "frames_received": "MAVLink frames received",
        "frames_rejected": "MAVLink frames or states rejected",
        "frames_rejected_by_reason": "{reason: count} of everything rejected",
        "saturated_periods": "periods in which the actuator limits cut the command",
        "telemetry_published": "samples published",
        "telemetry_dropped": "samples dropped by the bounded hand-off (drop-oldest)",
    },
    "events": {
        "event": "bound_violation | bound_recovered | failsafe_enter | failsafe_exit | mode_change | "
                 "saturation_start | saturation_end | bound_rearmed | actuator_failed | bounds_infeasible | "
                 "vehicle_refused | param_set | param_refused | armed | disarmed | mission_uploaded | mission_current | "
                 "mission_item_reached | mission_complete | mission_check | reposition",
        "detail": "text",
    },
}
#: Fields a payload may carry beyond its topic's (a replayed foreign log's status says so).
OPTIONAL: dict[str, dict[str, str]] = {
    "status": {"replayed_from": "the log a replayed sample came from", "note": "what the replay (or the service: why it does not "
               "control the vehicle) wants a viewer to know",
               "actuators_failed": "{actuator: lost | stuck} declared failed (flights with actuators)",
               "allocation_unmet_periods": "periods the allocation could not meet the law's wrench"},
    "wrench": {"demand_frd": "the law's wrench before allocation, [N ×3, N·m ×3] body FRD (with actuators)",
               "actuator_commands": "the allocation's commands, N and rad in the actuator set's order",
               "actuator_positions": "the actuators' reported positions, same order"},
}
COMMON = ("schema", "topic", "vehicle_id", "seq", "step", "t_s", "wall_time_unix_s")


def key(vehicle_id: str, topic: str) -> str:
    return f"{KEY_PREFIX}/{vehicle_id}/{topic}"


def validate(payload: dict) -> None:
    """Raise ValueError naming what is wrong with a payload (schema, topic, fields)."""
    if payload.get("schema") != SCHEMA:
        raise ValueError(f"schema is {payload.get('schema')!r}, expected {SCHEMA!r}")
    topic = payload.get("topic")
    if topic not in FIELDS:
        raise ValueError(f"unknown topic {topic!r}")
    missing = [f for f in (*COMMON, *FIELDS[topic]) if f not in payload]
    if missing:
        raise ValueError(f"topic {topic}: missing fields {missing}")
