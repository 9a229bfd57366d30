"""Telemetry payloads built in one place from the product's objects, so that the live service
and the replay of a recorded flight publish exactly the fields ``schema.FIELDS`` documents.

Each topic has a builder returning its fields (lists of floats, strings, bools, ints; never a
NaN or an inf: JSON has none, non-finite numbers become null), its numbers rounded to the
field's published resolution (``schema.RESOLUTION``); :func:`envelope` adds the common fields. Builders are cheap (they run in the control loop, decimated per topic); the
JSON encoding happens later, off the loop, in the publisher.
"""

from __future__ import annotations

import math

from airship_fc.telemetry.schema import FIELDS, OPTIONAL, RESOLUTION, SCHEMA


def _floats(a) -> list:
    return a.tolist() if hasattr(a, "tolist") else [float(v) for v in a]


def quantized(values, name: str) -> list:
    """``values`` as field ``name`` publishes them: rounded to its resolution (correctly
    rounded, so the JSON text is the short decimal), non-finite numbers as null."""
    d = RESOLUTION[name]
    if isinstance(d, str):  # "Ng": N significant digits
        form = f"{{:.{d}}}"
        return [float(form.format(v)) if math.isfinite(v) else None for v in _floats(values)]
    return [round(v, d) if math.isfinite(v) else None for v in _floats(values)]


def _q1(v, name: str):
    return None if v is None else quantized([v], name)[0]


def envelope(topic: str, vehicle_id: str, seq: int, step: int | None, t_s: float, wall_time_unix_s: float,
             fields: dict) -> dict:
    """The complete payload: the common fields of every sample, then the topic's."""
    return {"schema": SCHEMA, "topic": topic, "vehicle_id": vehicle_id, "seq": seq, "step": step,
            "t_s": _q1(t_s, "t_s"), "wall_time_unix_s": round(wall_time_unix_s, 6), **fields}


def state(y, x, source: str) -> dict:
    """``y`` = [NED m; roll, pitch, yaw rad], ``x`` = [body FRD m/s; rad/s] (6 each); NaN (a
    replayed log's span without a position fix) becomes null."""
    y, x = _floats(y), _floats(x)
    return {"position_ned_m": quantized(y[:3], "position_ned_m"), "attitude_rad": quantized(y[3:], "attitude_rad"),
            "velocity_frd_m_s": quantized(x[:3], "velocity_frd_m_s"),
            "rates_frd_rad_s": quantized(x[3:], "rates_frd_rad_s"), "source": source}


def reference(ref) -> dict:
    """``ref`` (3, 6): y_c, ẏ_c, ÿ_c (the first two are published)."""
    y_c, y_c_dot = _floats(ref[0]), _floats(ref[1])
    return {"position_ned_m": quantized(y_c[:3], "position_ned_m"), "attitude_rad": quantized(y_c[3:], "attitude_rad"),
            "velocity_ned_m_s": quantized(y_c_dot[:3], "velocity_ned_m_s"),
            "attitude_rate_rad_s": quantized(y_c_dot[3:], "attitude_rate_rad_s")}


def errors(e1, varpi, violation: bool) -> dict:
    """Tracking error e1 (m, rad) against the bound ϖ (same units), and the normalized error."""
    e, w = _floats(e1), _floats(varpi)
    ne = [abs(a) / b for a, b in zip(e, w)]  # from the unrounded numbers
    return {"position_error_ned_m": quantized(e[:3], "position_error_ned_m"),
            "attitude_error_rad": quantized(e[3:], "attitude_error_rad"),
            "position_bound_m": quantized(w[:3], "position_bound_m"),
            "attitude_bound_rad": quantized(w[3:], "attitude_bound_rad"),
            "normalized_error": quantized(ne, "normalized_error"),
            "normalized_error_max": _q1(max(ne), "normalized_error_max"), "violation": bool(violation)}


def observer(name: str, delta_hat) -> dict:
    """The disturbance estimate δ̂ (body FRD, N ×3, N·m ×3) of observer ``name``."""
    d = _floats(delta_hat)
    return {"observer": name, "disturbance_force_frd_n": quantized(d[:3], "disturbance_force_frd_n"),
            "disturbance_torque_frd_n_m": quantized(d[3:], "disturbance_torque_frd_n_m")}


def wrench(wrench_body, valid_mask: int, saturated_axes, actuators=None) -> dict:
    """The applied wrench (body FRD, N ×3, N·m ×3), its valid mask, the axes the limits cut;
    with ``actuators`` = (demand, commands, positions) the optional actuator fields."""
    w = _floats(wrench_body)
    out = {"force_frd_n": quantized(w[:3], "force_frd_n"), "torque_frd_n_m": quantized(w[3:], "torque_frd_n_m"),
           "valid_mask": valid_mask, "saturated_axes": list(saturated_axes)}
    if actuators is not None:
        demand, commands, positions = actuators
        out["demand_frd"] = quantized(demand, "demand_frd")
        out["actuator_commands"] = quantized(commands, "actuator_commands")
        out["actuator_positions"] = None if positions is None else quantized(positions, "actuator_positions")
    return out


def status(**values) -> dict:
    """Every documented status field (those not given are null, e.g. for a replayed foreign
    log), plus the documented optional ones given; an unknown name is a bug, so it raises."""
    unknown = set(values) - set(FIELDS["status"]) - set(OPTIONAL["status"])
    if unknown:
        raise TypeError(f"status: unknown fields {sorted(unknown)}")
    for name in ("state_age_s", "period_jitter_p99_ms", "compute_p99_ms"):
        if values.get(name) is not None:
            values[name] = _q1(values[name], name)
    return {name: values.get(name) for name in FIELDS["status"]} | {
        k: v for k, v in values.items() if k in OPTIONAL["status"]}


def truth(q, disturbance, wrench_body, actuators=None) -> dict:
    """The ground truth of one period (logs only): ``q`` = [NED m, roll/pitch/yaw rad, body FRD
    m/s, rad/s], the true disturbance and the applied wrench (body FRD); ``actuators`` =
    (positions, airspeed m/s, power W) with actuators."""
    q = _floats(q)
    out = {"position_ned_m": quantized(q[:3], "position_ned_m"), "attitude_rad": quantized(q[3:6], "attitude_rad"),
           "velocity_frd_m_s": quantized(q[6:9], "velocity_frd_m_s"),
           "rates_frd_rad_s": quantized(q[9:12], "rates_frd_rad_s"),
           "disturbance_frd": quantized(disturbance, "disturbance_frd"), "wrench_frd": quantized(wrench_body, "wrench_frd")}
    if actuators is not None:
        positions, airspeed, power = actuators
        out["actuator_positions"] = quantized(positions, "actuator_positions")
        out["airspeed_m_s"], out["power_w"] = _q1(airspeed, "airspeed_m_s"), _q1(power, "power_w")
    return out


def event(name: str, detail: str) -> dict:
    return {"event": name, "detail": detail}
