"""Can the actuators fly this reference? The wrench a trajectory needs, and whether it fits.

:func:`reference_wrench` is inverse dynamics along the reference: the body wrench that makes
the nominal model follow ``y_c(t)`` exactly (``ẋ_c = R⁻¹ (ÿ_c − Ṙ x_c)``, ``x_c = R⁻¹ ẏ_c``),
in the expected air mass, computed with the model's own derivative (linear in the wrench:
``τ = M (ẋ_c − ẋ|τ=0)``), minus an expected disturbance (e.g. the observer's δ̂ in flight).
:func:`check_wrenches` allocates each of those wrenches and reports the worst shortfall per
axis. A reference that fails here cannot be tracked by any law; one that passes with margin
leaves the margin for the transient, turbulence and the law's corrections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.core.actuator_set import AXES
from airship_fc.core.allocation import Allocator
from airship_fc.core.kinematics import FrameTerms, ned_to_frd
from airship_fc.core.model import AirshipModel


def reference_wrench(model: AirshipModel, trajectory, t: float, air=None, disturbance=None) -> tuple:
    """(τ (6,) N, N·m, airspeed m/s) for following ``trajectory`` at ``t`` in the air mass
    ``air`` = (velocity, acceleration) NED (None: still air), with the expected disturbance
    wrench ``disturbance`` (6,) already acting (it is subtracted)."""
    ref = trajectory.evaluate(t)
    y = ref[0]
    fr = FrameTerms()
    fr.update(y[3], y[4], y[5], [0.0] * 6)
    x = fr.R_inv @ ref[1]
    fr.update(y[3], y[4], y[5], x.tolist())
    x_dot = fr.R_inv @ (ref[2] - fr.rdot_x)
    q = np.concatenate([y, x]).tolist()
    free = np.array(model.derivative_list(q, [0.0] * 6, air)[6:])
    tau = model.M @ (x_dot - free)
    if disturbance is not None:
        tau = tau - np.asarray(disturbance, dtype=float)
    u, v, w = x[:3].tolist()
    if air is not None:
        cu, cv, cw = ned_to_frd(*y[3:6].tolist(), air[0])
        u, v, w = u - cu, v - cv, w - cw
    return tau, math.sqrt(u * u + v * v + w * w)


def reference_wrenches(model: AirshipModel, trajectory, times, air_at):
    """:func:`reference_wrench` at each of ``times`` in the air ``air_at(t, altitude_m)`` gives
    (None: still air), the altitude the reference's own: yields (t, τ, airspeed, air)."""
    for t in times:
        air = air_at(t, -trajectory.evaluate(t)[0][2])
        tau, airspeed = reference_wrench(model, trajectory, t, air)
        yield t, tau, airspeed, air


@dataclass(frozen=True)
class WrenchCheck:
    """Result of :func:`check_wrenches`: ``feasible`` (every sample met within the allocator's
    tolerance, each axis used at most ``margin`` of its authority), ``worst_time_s`` and
    ``worst_axis`` of the largest shortfall, ``shortfall`` per axis (N, N·m: the largest
    |achieved − needed|), ``utilization`` per axis (largest |needed| / authority at that
    sample's airspeed), ``needed_max`` per axis (N, N·m)."""

    feasible: bool
    worst_time_s: float | None
    worst_axis: str | None
    shortfall: tuple
    utilization: tuple
    needed_max: tuple

    def describe(self) -> str:
        util = ", ".join(f"{a} {u:.0%}" for a, u in zip(AXES, self.utilization))
        if self.feasible:
            return f"the reference fits the actuators (largest use of authority per axis: {util})"
        i = AXES.index(self.worst_axis)
        unit = "N" if i < 3 else "N·m"
        if self.shortfall[i] <= 0.0 or all(s == 0.0 for s in self.shortfall):
            return (f"the reference leaves too little margin: at t = {self.worst_time_s:.1f} s it needs "
                    f"{self.utilization[i]:.0%} of the {self.worst_axis} authority; per axis: {util}")
        return (f"the reference needs more than the actuators give: at t = {self.worst_time_s:.1f} s, "
                f"{self.worst_axis} short by {self.shortfall[i]:.4g} {unit} (needs up to {self.needed_max[i]:.4g} "
                f"{unit}); largest use of authority per axis: {util}")


def check_wrenches(allocator: Allocator, times, wrenches, airspeeds, margin: float = 0.8) -> WrenchCheck:
    """Allocate each needed wrench (rows of ``wrenches``) at its airspeed with ``allocator``
    (its failed actuators stay failed) and collect the shortfalls. Feasible when nothing is
    short and no axis needs more than ``margin`` of its authority."""
    short = np.zeros(6)
    util = np.zeros(6)
    needed = np.zeros(6)
    util_time = np.zeros(6)
    worst = (0.0, None, None)
    for t, tau, va in zip(times, wrenches, airspeeds):
        a = allocator.allocate(tau, va)
        auth = np.abs(allocator.effectiveness(va)) @ np.maximum(np.abs(allocator.lo), np.abs(allocator.hi))
        gap = np.abs(a.wrench - tau)
        short = np.maximum(short, gap)
        u = np.abs(tau) / np.maximum(auth, 1e-9)
        util_time = np.where(u > util, t, util_time)
        util = np.maximum(util, u)
        needed = np.maximum(needed, np.abs(tau))
        rel = gap / np.maximum(auth, 1e-9)
        j = int(np.argmax(rel))
        if a.unmet and rel[j] > worst[0]:
            worst = (float(rel[j]), float(t), AXES[j])
    ok = worst[1] is None and bool(np.all(util <= margin))
    if worst[1] is None and not ok:
        j = int(np.argmax(util))
        worst = (0.0, float(util_time[j]), AXES[j])
    return WrenchCheck(ok, worst[1], worst[2], tuple(short.tolist()), tuple(util.tolist()), tuple(needed.tolist()))


def check_fit(model: AirshipModel, actuators, delta_hat, held: dict, air, margin: float, reference, times):
    """Whether ``reference`` sampled at ``times`` fits ``actuators`` (those in ``held``, name ->
    {command index: position}, held there): :func:`reference_wrench` in the air ``air`` with the
    disturbance ``delta_hat`` expected, then :func:`check_wrenches`. A function of its arguments
    only (they pickle), so that another process can run it while the controller flies on."""
    taus, speeds = [], []
    for t in times:
        tau, va = reference_wrench(model, reference, t, air, delta_hat)
        taus.append(tau)
        speeds.append(va)
    probe = Allocator(actuators)
    for name, positions in held.items():
        probe.set_failed(name, positions)
    return check_wrenches(probe, times, taus, speeds, margin)
