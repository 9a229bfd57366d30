"""Control allocation: a demanded body wrench -> commands the actuators can take.

:class:`Allocator` solves the bounded, weighted least-squares problem
``min ‖W (B u − τ_d)‖² + ε‖u/s‖²`` on the box of the virtual inputs ``u`` of an
:class:`~airship_fc.core.actuator_set.ActuatorSet` with a warm-started active-set method
(:func:`solve_box_qp`; cross-checked against scipy's BVLS in tests/test_actuators.py), turns
``u`` into commands (thrust and tilt, deflection) and reports the axes it could not meet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from airship_fc.core.actuator_set import (
    AXES,
    ActuatorSet,
    commands_from_virtual_inputs,
    effectiveness_matrix,
    virtual_inputs,
)
from airship_fc.core.linalg import gram, matvec, solve
from airship_fc.errors import ParameterError

NO_START = np.zeros(0)  #: "no warm start" for :func:`solve_box_qp` (an empty array: one type for both forms)


def solve_box_qp(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, z0=NO_START,
                 max_iter: int = 0) -> tuple[np.ndarray, int]:
    """min ½ zᵀ H z − gᵀ z subject to lo ≤ z ≤ hi, H symmetric positive definite (n ≤ ~20).

    Primal active-set method (Nocedal & Wright, Numerical Optimization, §16.5) from the
    feasible start ``clip(z0)`` (``z0`` empty or None: from 0): solve the free variables with
    the others at their bounds; if that leaves the box, step to the first bound hit and fix
    it; else release the fixed variable whose multiplier has the wrong sign. Returns (z,
    iterations). A warm start from the previous period's solution usually ends in one or two
    solves. ``max_iter`` 0: 4n + 10. Written on index arrays and scalar loops so that the
    compiled loop (airship_fc.compiled) runs this very function.
    """
    n = g.shape[0]
    if z0 is None:
        z0 = NO_START
    z = np.empty(n)
    at_lo = np.zeros(n, dtype=np.bool_)
    at_hi = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        z[i] = min(max(0.0 if z0.shape[0] == 0 else z0[i], lo[i]), hi[i])
        span = hi[i] - lo[i]
        at_lo[i] = z[i] <= lo[i] + 1e-12 * span
        at_hi[i] = z[i] >= hi[i] - 1e-12 * span and not at_lo[i]
    tol = 1e-10 * (1.0 + np.abs(g).max())
    it = 0
    for it in range(1, (max_iter if max_iter > 0 else 4 * n + 10) + 1):
        fixed = at_lo | at_hi
        fi = np.flatnonzero(~fixed)
        if fi.shape[0] > 0:
            fx = np.flatnonzero(fixed)
            Hf = H[fi]  # (numpy's a[:, idx] is Fortran-ordered, numba's C-ordered: one layout for both)
            rhs = g[fi] - matvec(np.ascontiguousarray(Hf[:, fx]), z[fx]) if fx.shape[0] > 0 else g[fi]
            zf = solve(np.ascontiguousarray(Hf[:, fi]), rhs)
            outside = False
            for m in range(fi.shape[0]):
                if zf[m] < lo[fi[m]] or zf[m] > hi[fi[m]]:
                    outside = True
            if outside:  # step to the first bound on the way, and fix it there
                d = np.empty(fi.shape[0])
                a = np.empty(fi.shape[0])
                for m in range(fi.shape[0]):
                    cur = z[fi[m]]
                    d[m] = zf[m] - cur
                    a[m] = (lo[fi[m]] - cur) / d[m] if d[m] < 0 else ((hi[fi[m]] - cur) / d[m] if d[m] > 0 else np.inf)
                j = int(np.argmin(a))
                alpha = min(max(float(a[j]), 0.0), 1.0)
                for m in range(fi.shape[0]):
                    z[fi[m]] = z[fi[m]] + alpha * d[m]
                idx = fi[j]
                if d[j] < 0:
                    z[idx] = lo[idx]
                    at_lo[idx] = True
                else:
                    z[idx] = hi[idx]
                    at_hi[idx] = True
                continue
            for m in range(fi.shape[0]):
                z[fi[m]] = zf[m]
        grad = H @ z - g
        wrong = np.empty(n)  # > 0: moving that bound variable inward lowers the cost
        for i in range(n):
            wrong[i] = (-grad[i] if at_lo[i] else 0.0) + (grad[i] if at_hi[i] else 0.0)
        j = int(np.argmax(wrong))
        if wrong[j] <= tol:
            return z, it
        at_lo[j] = False
        at_hi[j] = False
    return z, it


def box_stage(B, lo, hi, scale, tau, w, damping, warm, smoothing, near):
    """The bounded weighted least squares of :class:`Allocator` on the effectiveness ``B``:
    ``min ‖W (B u − τ)‖² + damping ‖u/s‖² + smoothing ‖(u − u_near)/s‖²`` over ``lo ≤ u ≤ hi``,
    solved in the scaled inputs ``z = u/s`` from the warm start ``warm`` (scaled; empty: none);
    ``near`` the scaled u_near (empty: no such term); returns (z, iterations)."""
    A = np.ascontiguousarray((w.reshape(-1, 1) * B) * scale.reshape(1, -1))  # one layout in both forms
    H = gram(A)
    g = A.T @ (w * tau)
    pulled = near.shape[0] == g.shape[0] and smoothing.shape[0] == g.shape[0]
    for i in range(H.shape[0]):
        H[i, i] += damping
        if pulled:
            H[i, i] += smoothing[i]
            g[i] += smoothing[i] * near[i]
    return solve_box_qp(H, g, lo / scale, hi / scale, warm)


def thrust_stage(B, tau, w, commands, positions, vectored, prop_vi, prop_ci, thrust_lo, thrust_hi, lo, hi, fin_v,
                 fin_c, damping, warm, smoothing):
    """Stage 2 of :meth:`Allocator.allocate`: thrusts and fins along the present tilts (a
    vectored propeller's two columns combined at its tilt in ``positions``); writes the thrust
    and fin commands into ``commands``; returns (the wrench they give, iterations, z). With
    ``smoothing`` (the box stage's, per virtual input) each thrust and fin is pulled toward its
    previous command (the warm start)."""
    n_p = vectored.shape[0]
    n_f = B.shape[1] - fin_v
    B2 = np.empty((6, n_p + n_f))
    for n in range(n_p):
        vi = prop_vi[n]
        if vectored[n]:
            lam = positions[prop_ci[n] + 1]
            B2[:, n] = math.cos(lam) * B[:, vi] + math.sin(lam) * B[:, vi + 1]
        else:
            B2[:, n] = B[:, vi]
    B2[:, n_p:] = B[:, fin_v:]
    lo2 = np.concatenate((thrust_lo, lo[fin_v:]))
    hi2 = np.concatenate((thrust_hi, hi[fin_v:]))
    scale = np.maximum(np.maximum(np.abs(lo2), np.abs(hi2)), 1e-12)
    s2 = NO_START
    if smoothing.shape[0] > 0:
        s2 = np.empty(n_p + n_f)
        for n in range(n_p):
            s2[n] = smoothing[prop_vi[n]]
        s2[n_p:] = smoothing[fin_v:]
    z, it = box_stage(B2, lo2, hi2, scale, tau, w, damping, warm, s2, warm)
    v = z * scale
    for n in range(n_p):
        commands[prop_ci[n]] = v[n]
    commands[fin_c:] = v[n_p:]
    return B2 @ v, it, z


def allocate_wrench(tau, B, scale, lo, hi, axis_weights, damping, smoothing, tolerance, staged, tilt_every, layout, prop_vi,
                    prop_ci, thrust_lo, thrust_hi, fin_v, fin_c, positions, z, z2, tilt_commands, since_tilt, tau_box):
    """One :meth:`Allocator.allocate` on arrays: the effectiveness ``B`` at this airspeed, the
    allocator's bounds and settings, the set's ``layout`` (ActuatorSet.layout), its state
    (warm starts ``z``, ``z2``, the tilts' targets, periods since the box stage; empty arrays:
    none yet). ``tau_box`` the wrench the box stage (the tilts' targets) solves for: ``tau``, or
    when staged with a tilt filter its low-passed form (the thrust stage always meets ``tau``).
    Returns (commands, virtual inputs or empty, achieved wrench, the axes missed, iterations,
    and the new state z, z2, tilt targets, periods since)."""
    auth = np.abs(B) @ scale
    w = axis_weights / np.maximum(auth, 1e-9)
    it = 0
    u = NO_START
    if not staged or tilt_commands.shape[0] == 0 or since_tilt >= tilt_every:
        near = virtual_inputs(positions, layout[0]) / scale if staged and smoothing.shape[0] > 0 else NO_START
        z, it = box_stage(B, lo, hi, scale, tau_box, w, damping, z, smoothing, near)
        u = z * scale
        commands = commands_from_virtual_inputs(u, layout[0], layout[1], layout[2], layout[3], layout[4],
                                                positions if smoothing.shape[0] > 0 else positions[:0])
        tilt_commands = commands.copy()
        since_tilt = 1
    else:  # the tilts' targets move slowly: the box stage every tilt_every periods
        commands = tilt_commands.copy()
        since_tilt += 1
    if staged:
        achieved, it2, z2 = thrust_stage(B, tau, w, commands, positions, layout[0], prop_vi, prop_ci, thrust_lo,
                                         thrust_hi, lo, hi, fin_v, fin_c, damping, z2, smoothing)
        it += it2
    else:
        achieved = B @ virtual_inputs(commands, layout[0])
    miss = np.abs(achieved - tau) > tolerance * np.maximum(auth, 1e-9)
    return commands, u, achieved, miss, it, z, z2, tilt_commands, since_tilt


class AllocatorRecord(NamedTuple):
    """An allocator as the shared step functions take it: the set's effectiveness (``props``
    static columns, ``fins`` per unit q·δ, ``q_half`` = ρ/2), the box (``lo``, ``hi``, ``scale``)
    and settings, the set's ``layout`` and stage-2 indices (:class:`Allocator`), and its state:
    the warm starts ``z`` and ``z2``, the tilts' targets ``tilt`` (each valid when its ``has_*``
    is set), the periods since the box stage ``since``."""

    props: np.ndarray
    fins: np.ndarray
    q_half: float
    scale: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    axis_weights: np.ndarray
    damping: float
    smoothing: np.ndarray
    tolerance: float
    tilt_every: int
    vectored: bool
    layout: tuple
    prop_vi: np.ndarray
    prop_ci: np.ndarray
    thrust_lo: np.ndarray
    thrust_hi: np.ndarray
    fin_v: int
    fin_c: int
    z: np.ndarray
    has_z: np.ndarray  # (1,) bool
    z2: np.ndarray
    has_z2: np.ndarray
    tilt: np.ndarray
    has_tilt: np.ndarray
    since: np.ndarray  # (1,) int
    tilt_gain: float  # the tilt filter's gain per period, dt / (T + dt); 0: off
    tau_slow: np.ndarray  # (6,) the demand low-passed for the box stage (valid when has_slow)
    has_slow: np.ndarray  # (1,) bool


def allocate(a: AllocatorRecord, tau, airspeed_m_s: float, positions, staged: bool):
    """One allocation of ``tau`` (6,) at the airspeed (the one composition of
    :meth:`Allocator.allocate`): returns (commands, virtual inputs or empty, achieved wrench,
    the axes missed, iterations) and keeps the warm starts in ``a``. ``positions`` the
    actuators' present positions (used when ``staged``)."""
    # the state's arrays taken out once, before any branch (docs/performance.md)
    a_z, has_z, a_z2, has_z2, a_tilt, has_tilt, a_since = a.z, a.has_z, a.z2, a.has_z2, a.tilt, a.has_tilt, a.since
    tau_slow, has_slow, k = a.tau_slow, a.has_slow, a.tilt_gain
    B = effectiveness_matrix(a.props, a.fins, a.q_half * airspeed_m_s * airspeed_m_s)
    tau_box = tau
    if staged and k > 0.0:  # the swivels follow the demand's slow part; the thrusts meet all of it
        for i in range(6):
            tau_slow[i] = tau_slow[i] + k * (tau[i] - tau_slow[i]) if has_slow[0] else tau[i]
        has_slow[0] = True
        tau_box = tau_slow
    commands, u, achieved, miss, it, z, z2, tilt, since = allocate_wrench(
        tau, B, a.scale, a.lo, a.hi, a.axis_weights, a.damping, a.smoothing, a.tolerance, staged, a.tilt_every, a.layout,
        a.prop_vi, a.prop_ci, a.thrust_lo, a.thrust_hi, a.fin_v, a.fin_c, positions if staged else positions[:0],
        a_z if has_z[0] else a_z[:0], a_z2 if has_z2[0] else a_z2[:0], a_tilt if has_tilt[0] else a_tilt[:0],
        a_since[0], tau_box)
    for dst, has, src in ((a_z, has_z, z), (a_z2, has_z2, z2), (a_tilt, has_tilt, tilt)):
        if src.shape[0] == dst.shape[0]:
            dst[:] = src
            has[0] = True
    a_since[0] = since
    return commands, u, achieved, miss, it


@dataclass(frozen=True)
class Allocation:
    """One allocation: ``commands`` (N, rad, the set's command order), ``virtual`` inputs
    (None in a period where the box stage did not run),
    ``wrench`` (6,) what the commands produce at the airspeed used, ``unmet`` the axes whose
    demand could not be met (beyond ``tolerance`` of the axis's authority), ``iterations``."""

    commands: np.ndarray
    virtual: np.ndarray
    wrench: np.ndarray
    unmet: tuple
    iterations: int


#: residual weights per axis (over each axis's authority): attitude first. When the demand is
#: beyond the actuators, a newton-metre short on yaw (an airship's unstable axis: the Munk moment)
#: costs ten times a newton short on surge — as autopilot mixers give attitude priority over
#: thrust (docs/decisions.md §17)
ATTITUDE_FIRST = (1.0, 1.0, 1.0, 10.0, 10.0, 10.0)


def _smoothing(actuators, smoothing) -> np.ndarray:
    """Per virtual input the weight of ‖(u − u_now)/s‖²: (propellers', fins'); none: empty."""
    sp, sf = float(smoothing[0]), float(smoothing[1])
    if sp == 0.0 and sf == 0.0:
        return NO_START
    w = []
    for p in actuators.propellers:
        w += [sp] * (2 if p.vectored else 1)
    w += [sf] * len(actuators.fins)
    return np.array(w)


class Allocator:
    """Bounded weighted least squares from a demanded wrench to actuator commands.

    The residual of each axis is weighted by ``axis_weights`` (default :data:`ATTITUDE_FIRST`)
    over the axis's authority at the current airspeed (a newton of surge is not a newton-metre
    of yaw); the inputs are scaled to
    their box, and a small damping ``damping`` (on the scaled inputs) makes the solution unique
    (the least actuator effort among equal residuals). Failed actuators are held at their
    reported position (:meth:`set_failed`) and the rest share the demand. Its settings and
    state are its :class:`AllocatorRecord` (``record``).
    """

    def __init__(self, actuators: ActuatorSet, axis_weights=ATTITUDE_FIRST, damping: float = 1e-6,
                 tolerance: float = 0.01, tilt_every: int = 10, smoothing=(0.0, 0.0), tilt_gain: float = 0.0):
        self.actuators = actuators
        lo, hi = actuators.virtual_bounds()
        props, fins = actuators.unit_columns()
        # stage 2 (thrust along the tilts as they are): per propeller its virtual and command
        # indices and thrust range, then the fins
        vi = ci = 0
        prop_vi, prop_ci = [], []
        for p in actuators.propellers:
            prop_vi.append(vi)
            prop_ci.append(ci)
            vi += 2 if p.vectored else 1
            ci += 2 if p.vectored else 1
        nv, nc = actuators.n_virtual, actuators.n_commands
        n2 = len(actuators.propellers) + len(actuators.fins)
        self.record = AllocatorRecord(
            props, fins, 0.5 * actuators.air_density_kg_m3, np.maximum(np.maximum(np.abs(lo), np.abs(hi)), 1e-12),
            lo, hi, np.asarray(axis_weights, dtype=float), float(damping), _smoothing(actuators, smoothing), float(tolerance), int(tilt_every),
            any(p.vectored for p in actuators.propellers), actuators.layout, np.array(prop_vi, dtype=np.int64),
            np.array(prop_ci, dtype=np.int64), np.array([p.thrust_range_n[0] for p in actuators.propellers], dtype=float),
            np.array([p.thrust_range_n[1] for p in actuators.propellers], dtype=float), vi, ci,
            np.zeros(nv), np.zeros(1, dtype=np.bool_), np.zeros(n2), np.zeros(1, dtype=np.bool_), np.zeros(nc),
            np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64), float(tilt_gain), np.zeros(6),
            np.zeros(1, dtype=np.bool_))

    @property
    def lo(self) -> np.ndarray:
        return self.record.lo

    @property
    def hi(self) -> np.ndarray:
        return self.record.hi

    @property
    def vectored(self) -> bool:
        return self.record.vectored

    def set_failed(self, name: str, positions: dict[int, float] | None = None) -> None:
        """Hold actuator ``name`` where it is: a lost propeller produces no force (positions
        None), a stuck one stays at its reported command positions {command index: value}."""
        acts, r = self.actuators, self.record
        idx = acts.command_index(name)
        fixed = np.zeros(acts.n_commands)
        for i in idx:
            fixed[i] = (positions or {}).get(i, 0.0)
        v = acts.virtual_from_commands(fixed)
        for j in self._virtual_index(name):
            r.lo[j] = r.hi[j] = v[j]
        for n, p in enumerate(acts.propellers):
            if p.name == name:
                r.thrust_lo[n] = r.thrust_hi[n] = fixed[idx[0]]
        r.has_z[0] = r.has_z2[0] = r.has_tilt[0] = r.has_slow[0] = False

    def _virtual_index(self, name: str) -> list[int]:
        i = 0
        for p in self.actuators.propellers:
            k = 2 if p.vectored else 1
            if p.name == name:
                return list(range(i, i + k))
            i += k
        for f in self.actuators.fins:
            if f.name == name:
                return [i]
            i += 1
        raise ParameterError(f"no actuator named {name!r}", key="actuators")

    def effectiveness(self, airspeed_m_s: float) -> np.ndarray:
        r = self.record
        return effectiveness_matrix(r.props, r.fins, r.q_half * airspeed_m_s * airspeed_m_s)

    def allocate(self, tau, airspeed_m_s: float, positions=None) -> Allocation:
        """Share ``tau`` (6,) at airspeed V_a. With ``positions`` (the actuators' present
        positions, command order) and vectored propellers, two stages: the tilts are commanded
        toward the directions the box solution wants, and the thrusts are solved again along
        the tilts *as they are* — a tilt slews at a few degrees per second, so within one
        period a vectored propeller is a fixed-direction one; the wrench returned is what the
        thrusts give at the present tilts. The box stage (the tilts' targets) runs every
        ``tilt_every`` periods, the thrust stage every period (:func:`allocate_wrench`)."""
        staged = positions is not None and self.vectored
        pos = np.asarray(positions, dtype=float) if staged else NO_START
        commands, u, achieved, miss, it = allocate(self.record, np.asarray(tau, dtype=float), airspeed_m_s, pos, staged)
        unmet = tuple(a for a, m in zip(AXES, miss.tolist()) if m)
        return Allocation(commands, u if u.shape[0] else None, achieved, unmet, it)
