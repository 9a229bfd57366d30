"""Control allocation: a demanded body wrench -> commands the actuators can take.

:class:`Allocator` solves the bounded, weighted least-squares problem
``min ‖W (B u − τ_d)‖² + ε‖u/s‖²`` on the box of the virtual inputs ``u`` of an
:class:`~airship_fc.core.actuators.ActuatorSet` with a warm-started active-set method
(:func:`solve_box_qp`; cross-checked against scipy's BVLS in tests/test_actuators.py), turns
``u`` into commands (thrust and tilt, deflection) and reports the axes it could not meet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.core.actuators import AXES, ActuatorSet
from airship_fc.errors import ParameterError


def solve_box_qp(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, z0=None,
                 max_iter: int | None = None) -> tuple[np.ndarray, int]:
    """min ½ zᵀ H z − gᵀ z subject to lo ≤ z ≤ hi, H symmetric positive definite (n ≤ ~20).

    Primal active-set method (Nocedal & Wright, Numerical Optimization, §16.5) from the
    feasible start ``clip(z0)``: solve the free variables with the others at their bounds; if
    that leaves the box, step to the first bound hit and fix it; else release the fixed
    variable whose multiplier has the wrong sign. Returns (z, iterations). A warm start from the
    previous period's solution usually ends in one or two solves.
    """
    n = len(g)
    z = np.clip(np.zeros(n) if z0 is None else np.asarray(z0, dtype=float), lo, hi)
    span = hi - lo
    at_lo = z <= lo + 1e-12 * span
    at_hi = (z >= hi - 1e-12 * span) & ~at_lo
    tol = 1e-10 * (1.0 + float(np.abs(g).max()))
    it = 0
    for it in range(1, (max_iter or 4 * n + 10) + 1):
        fixed = at_lo | at_hi
        free = ~fixed
        if free.any():
            rhs = g[free] - H[np.ix_(free, fixed)] @ z[fixed] if fixed.any() else g[free]
            zf = np.linalg.solve(H[np.ix_(free, free)], rhs)
            lf, hf, cur = lo[free], hi[free], z[free]
            if np.any(zf < lf) or np.any(zf > hf):
                d = zf - cur
                with np.errstate(divide="ignore", invalid="ignore"):
                    a = np.where(d < 0, (lf - cur) / d, np.where(d > 0, (hf - cur) / d, np.inf))
                j = int(np.argmin(a))
                alpha = min(max(float(a[j]), 0.0), 1.0)
                z[free] = cur + alpha * d
                idx = np.flatnonzero(free)[j]
                if d[j] < 0:
                    z[idx] = lo[idx]
                    at_lo[idx] = True
                else:
                    z[idx] = hi[idx]
                    at_hi[idx] = True
                continue
            z[free] = zf
        grad = H @ z - g
        wrong = np.where(at_lo, -grad, 0.0) + np.where(at_hi, grad, 0.0)  # > 0: moving inward lowers the cost
        j = int(np.argmax(wrong))
        if wrong[j] <= tol:
            return z, it
        at_lo[j] = at_hi[j] = False
    return z, it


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


class Allocator:
    """Bounded weighted least squares from a demanded wrench to actuator commands.

    The residual of each axis is weighted by ``axis_weights`` (default :data:`ATTITUDE_FIRST`)
    over the axis's authority at the current airspeed (a newton of surge is not a newton-metre
    of yaw); the inputs are scaled to
    their box, and a small damping ``damping`` (on the scaled inputs) makes the solution unique
    (the least actuator effort among equal residuals). Failed actuators are held at their
    reported position (:meth:`set_failed`) and the rest share the demand.
    """

    def __init__(self, actuators: ActuatorSet, axis_weights=ATTITUDE_FIRST, damping: float = 1e-6,
                 tolerance: float = 0.01, tilt_every: int = 10):
        self.actuators = actuators
        self.axis_weights = np.asarray(axis_weights, dtype=float)
        self.damping = float(damping)
        self.tolerance = float(tolerance)
        self.lo, self.hi = actuators.virtual_bounds()
        self.scale = np.maximum(np.maximum(np.abs(self.lo), np.abs(self.hi)), 1e-12)
        self._props, self._fins = actuators._unit_columns()
        self._q_half = 0.5 * actuators.air_density_kg_m3
        self._z = None
        self._z2 = None
        self.tilt_every = int(tilt_every)
        self._since_tilt = 0
        self._tilt_commands = None
        # stage 2 (thrust along the tilts as they are): per propeller its virtual and command
        # indices and thrust range, then the fins
        self._layout = []
        vi = ci = 0
        for p in actuators.propellers:
            k = 2 if p.vectored else 1
            self._layout.append((p.name, p.vectored, vi, ci, *p.thrust_range_n))
            vi += k
            ci += k
        self._fin_v, self._fin_c = vi, ci
        self._thrust_lo = np.array([lay[4] for lay in self._layout])
        self._thrust_hi = np.array([lay[5] for lay in self._layout])
        self.vectored = any(p.vectored for p in actuators.propellers)

    def set_failed(self, name: str, positions: dict[int, float] | None = None) -> None:
        """Hold actuator ``name`` where it is: a lost propeller produces no force (positions
        None), a stuck one stays at its reported command positions {command index: value}."""
        acts = self.actuators
        idx = acts.command_index(name)
        fixed = np.zeros(acts.n_commands)
        for i in idx:
            fixed[i] = (positions or {}).get(i, 0.0)
        v = acts.virtual_from_commands(fixed)
        vidx = self._virtual_index(name)
        for j in vidx:
            self.lo[j] = self.hi[j] = v[j]
        for n, lay in enumerate(self._layout):
            if lay[0] == name:
                self._thrust_lo[n] = self._thrust_hi[n] = fixed[idx[0]]
        self._z = self._z2 = self._tilt_commands = None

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
        q = self._q_half * airspeed_m_s * airspeed_m_s
        return np.hstack([self._props, q * self._fins])

    def _solve(self, B, lo, hi, scale, tau, w, warm):
        A = (w[:, None] * B) * scale[None, :]
        H = A.T @ A
        H[np.diag_indices_from(H)] += self.damping
        g = A.T @ (w * tau)
        z, it = solve_box_qp(H, g, lo / scale, hi / scale, warm)
        return z, it

    def allocate(self, tau, airspeed_m_s: float, positions=None) -> Allocation:
        """Share ``tau`` (6,) at airspeed V_a. With ``positions`` (the actuators' present
        positions, command order) and vectored propellers, two stages: the tilts are commanded
        toward the directions the box solution wants, and the thrusts are solved again along
        the tilts *as they are* — a tilt slews at a few degrees per second, so within one
        period a vectored propeller is a fixed-direction one; the wrench returned is what the
        thrusts give at the present tilts. The box stage (the tilts' targets) runs every
        ``tilt_every`` periods, the thrust stage every period."""
        tau = np.asarray(tau, dtype=float)
        B = self.effectiveness(airspeed_m_s)
        auth = np.abs(B) @ self.scale
        w = self.axis_weights / np.maximum(auth, 1e-9)
        staged = positions is not None and self.vectored
        it = 0
        if not staged or self._tilt_commands is None or self._since_tilt >= self.tilt_every:
            z, it = self._solve(B, self.lo, self.hi, self.scale, tau, w, self._z)
            self._z = z
            u = z * self.scale
            commands = self.actuators.commands_from_virtual(u)
            self._tilt_commands = commands.copy()
            self._since_tilt = 1
        else:  # the tilts' targets move slowly: the box stage every tilt_every periods
            u = None
            commands = self._tilt_commands.copy()
            self._since_tilt += 1
        if staged:
            achieved, it2 = self._thrust_stage(B, tau, w, commands, np.asarray(positions, dtype=float))
            it += it2
        else:
            achieved = B @ self.actuators.virtual_from_commands(commands)
        miss = np.abs(achieved - tau) > self.tolerance * np.maximum(auth, 1e-9)
        unmet = tuple(a for a, m in zip(AXES, miss) if m)
        return Allocation(commands, u, achieved, unmet, it)

    def _thrust_stage(self, B, tau, w, commands, positions):
        """Stage 2 of :meth:`allocate`: thrusts and fins along the present tilts; writes the
        thrust and fin commands into ``commands`` and returns the wrench they give."""
        cols, lo, hi = [], [], []
        for n, (name, vec, vi, ci, _, _) in enumerate(self._layout):
            if vec:
                lam = positions[ci + 1]
                cols.append(math.cos(lam) * B[:, vi] + math.sin(lam) * B[:, vi + 1])
            else:
                cols.append(B[:, vi])
        fins = B[:, self._fin_v:]
        B2 = np.column_stack(cols + ([fins] if fins.shape[1] else []))
        lo = np.concatenate([self._thrust_lo, self.lo[self._fin_v:]])
        hi = np.concatenate([self._thrust_hi, self.hi[self._fin_v:]])
        scale = np.maximum(np.maximum(np.abs(lo), np.abs(hi)), 1e-12)
        z, it = self._solve(B2, lo, hi, scale, tau, w, self._z2)
        self._z2 = z
        v = z * scale
        for n, (_, _, _, ci, _, _) in enumerate(self._layout):
            commands[ci] = v[n]
        commands[self._fin_c:] = v[len(self._layout):]
        return B2 @ v, it
