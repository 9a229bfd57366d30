"""Telemetry payloads built in one place from the product's objects, so that the live service
and the replay of a recorded flight publish exactly the fields ``schema.FIELDS`` documents.

Each topic has a builder returning its fields (lists of floats, strings, bools, ints) as they
are: builders are cheap, they run in the control loop (decimated per topic). :func:`envelope`,
off the loop (in the publisher thread), adds the common fields and gives every number its
published resolution (``schema.RESOLUTION``); a NaN or an inf becomes null (JSON has none).
"""

from __future__ import annotations

import math

from airship_fc.telemetry.schema import FIELDS, OPTIONAL, RESOLUTION, SCHEMA


def _floats(a) -> list:
    return a.tolist() if hasattr(a, "tolist") else [float(v) for v in a]


def quantized(values, name: str) -> list:
    """``values`` as field ``name`` publishes them: rounded to its resolution (correctly
    rounded, so the JSON text is the short decimal), non-finite numbers (and None) as null."""
    d = RESOLUTION[name]
    if isinstance(d, str):  # "Ng": N significant digits
        form = f"{{:.{d}}}"
        return [float(form.format(v)) if v is not None and math.isfinite(v) else None for v in _floats(values)]
    return [round(v, d) if v is not None and math.isfinite(v) else None for v in _floats(values)]


def _q1(v, name: str):
    return None if v is None else quantized([v], name)[0]


def published(fields: dict) -> dict:
    """``fields`` with every number at its field's resolution (a new dict)."""
    out = {}
    for name, v in fields.items():
        if name in RESOLUTION and v is not None:
            v = quantized(v, name) if isinstance(v, (list, tuple)) else _q1(v, name)
        out[name] = v
    return out


def envelope(topic: str, vehicle_id: str, seq: int, step: int | None, t_s: float, wall_time_unix_s: float,
             fields: dict) -> dict:
    """The complete payload as published: the common fields of every sample, then the topic's,
    every number at its resolution."""
    return {"schema": SCHEMA, "topic": topic, "vehicle_id": vehicle_id, "seq": seq, "step": step,
            "t_s": _q1(t_s, "t_s"), "wall_time_unix_s": round(wall_time_unix_s, 6), **published(fields)}


def state(y, x, source: str) -> dict:
    """``y`` = [NED m; roll, pitch, yaw rad], ``x`` = [body FRD m/s; rad/s] (6 each); NaN (a
    replayed log's span without a position fix) is published as null."""
    y, x = _floats(y), _floats(x)
    return {"position_ned_m": y[:3], "attitude_rad": y[3:], "velocity_frd_m_s": x[:3], "rates_frd_rad_s": x[3:],
            "source": source}


def reference(ref) -> dict:
    """``ref`` (3, 6): y_c, ẏ_c, ÿ_c (the first two are published)."""
    y_c, y_c_dot = _floats(ref[0]), _floats(ref[1])
    return {"position_ned_m": y_c[:3], "attitude_rad": y_c[3:], "velocity_ned_m_s": y_c_dot[:3],
            "attitude_rate_rad_s": y_c_dot[3:]}


def errors(e1, varpi, violation: bool) -> dict:
    """Tracking error e1 (m, rad) against the bound ϖ (same units), and the normalized error
    (from the unrounded numbers)."""
    e, w = _floats(e1), _floats(varpi)
    ne = [abs(a) / b for a, b in zip(e, w)]
    return {"position_error_ned_m": e[:3], "attitude_error_rad": e[3:], "position_bound_m": w[:3],
            "attitude_bound_rad": w[3:], "normalized_error": ne, "normalized_error_max": max(ne),
            "violation": bool(violation)}


def observer(name: str, delta_hat) -> dict:
    """The disturbance estimate δ̂ (body FRD, N ×3, N·m ×3) of observer ``name``."""
    d = _floats(delta_hat)
    return {"observer": name, "disturbance_force_frd_n": d[:3], "disturbance_torque_frd_n_m": d[3:]}


def wrench(wrench_body, valid_mask: int, saturated_axes, actuators=None) -> dict:
    """The applied wrench (body FRD, N ×3, N·m ×3), its valid mask, the axes the limits cut;
    with ``actuators`` = (demand, commands, positions) the optional actuator fields."""
    w = _floats(wrench_body)
    out = {"force_frd_n": w[:3], "torque_frd_n_m": w[3:], "valid_mask": valid_mask,
           "saturated_axes": list(saturated_axes)}
    if actuators is not None:
        demand, commands, positions = actuators
        out["demand_frd"] = _floats(demand)
        out["actuator_commands"] = _floats(commands)
        out["actuator_positions"] = None if positions is None else _floats(positions)
    return out


def status(**values) -> dict:
    """Every documented status field (those not given are null, e.g. for a replayed foreign
    log), plus the documented optional ones given; an unknown name is a bug, so it raises."""
    unknown = set(values) - set(FIELDS["status"]) - set(OPTIONAL["status"])
    if unknown:
        raise TypeError(f"status: unknown fields {sorted(unknown)}")
    return {name: values.get(name) for name in FIELDS["status"]} | {
        k: v for k, v in values.items() if k in OPTIONAL["status"]}


def truth(q, disturbance, wrench_body, actuators=None) -> dict:
    """The ground truth of one period (logs only): ``q`` = [NED m, roll/pitch/yaw rad, body FRD
    m/s, rad/s], the true disturbance and the applied wrench (body FRD); ``actuators`` =
    (positions, airspeed m/s, power W) with actuators."""
    q = _floats(q)
    out = {"position_ned_m": q[:3], "attitude_rad": q[3:6], "velocity_frd_m_s": q[6:9], "rates_frd_rad_s": q[9:12],
           "disturbance_frd": _floats(disturbance), "wrench_frd": _floats(wrench_body)}
    if actuators is not None:
        positions, airspeed, power = actuators
        out["actuator_positions"] = _floats(positions)
        out["airspeed_m_s"], out["power_w"] = float(airspeed), float(power)
    return out


def event(name: str, detail: str) -> dict:
    return {"event": name, "detail": detail}
