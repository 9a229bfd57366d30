"""Norm-normalized sign functions (Definition 1, eq. 1-2) and their derivatives (Remark 2).

The norm is taken over the *whole* vector, which is what makes every component of a
system driven by ``sig^n`` converge at the same instant (Lemma 3).

Regularisation (docs/decisions.md, "Singularity"): for n < 1, ``‖z‖^(n-1)`` is unbounded as
z -> 0, and so is the Jacobian. Every function here takes ``eps`` and uses
``‖z‖_eps = sqrt(‖z‖² + eps²)`` in place of ``‖z‖``. The regularised function is smooth,
its Jacobian below is its *exact* derivative (so finite differences check it), and for
``‖z‖ >> eps`` it equals the paper's function to relative order ``(eps/‖z‖)²``.
``eps = 0`` gives the paper's functions exactly (and 0 at z = 0, as Definition 1 says).

Two forms of the same definition: the readable numpy functions (:func:`sig`, :func:`sig_rate`,
...) and the scalar gains the per-step code uses on lists of floats (:func:`sig_gain`,
:func:`sig_pair_gain`, :func:`sig_pair_gains`): ``sig^n(z) = sig_gain(‖z‖_eps², n) z``. The
numpy functions are written with the scalar ones, and the tests check both against finite
differences and against each other.
"""

from __future__ import annotations

import math

import numpy as np


def sig_gain(sq_norm: float, n: float) -> float:
    """``‖z‖_eps^(n-1)`` from ``sq_norm = ‖z‖² + eps²``: the scalar with ``sig^n(z) = gain·z``."""
    return sq_norm ** (0.5 * (n - 1.0))


def sig_pair_gain(sq_norm: float, c1: float, n1: float, c2: float, n2: float) -> float:
    """The scalar ``g`` with ``c1 sig^n1(z) + c2 sig^n2(z) = g·z`` (one norm for both terms)."""
    return c1 * sig_gain(sq_norm, n1) + c2 * sig_gain(sq_norm, n2)


def sig_pair_gains(sq_norm: float, c1: float, n1: float, c2: float, n2: float) -> tuple[float, float]:
    """``(g, ρ)`` for ``f(z) = c1 sig^n1(z) + c2 sig^n2(z) = g·z``: ``g`` as :func:`sig_pair_gain`
    and ``ρ = ((n1-1) c1 ‖z‖^(n1-1) + (n2-1) c2 ‖z‖^(n2-1)) / ‖z‖²``, so that the rate is
    ``d/dt f(z(t)) = ρ (zᵀż) z + g ż`` (Remark 2; eq. 45-47 for ψ̇1)."""
    k1 = c1 * sig_gain(sq_norm, n1)
    k2 = c2 * sig_gain(sq_norm, n2)
    return k1 + k2, ((n1 - 1.0) * k1 + (n2 - 1.0) * k2) / sq_norm


def sign_n(z: np.ndarray) -> np.ndarray:
    """eq. (1): z/‖z‖, and 0 at z = 0."""
    nrm = math.sqrt(float(z @ z))
    return z / nrm if nrm > 0.0 else np.zeros_like(z)


def sig(z: np.ndarray, n: float, eps: float = 0.0) -> np.ndarray:
    """eq. (2): ``sig^n(z) = ‖z‖^n sign_n(z) = ‖z‖^(n-1) z`` (regularised by ``eps``)."""
    n2 = float(z @ z) + eps * eps
    if n2 == 0.0:
        return np.zeros_like(z)
    return sig_gain(n2, n) * z


def sig_jacobian(z: np.ndarray, n: float, eps: float = 0.0) -> np.ndarray:
    """Remark 2: ``∂sig^n/∂z = (n-1)‖z‖^(n-3) z zᵀ + ‖z‖^(n-1) I`` (an (m, m) array)."""
    n2 = float(z @ z) + eps * eps
    if n2 == 0.0:
        raise ZeroDivisionError("sig^n has no Jacobian at z = 0 without regularisation (eps > 0)")
    g = sig_gain(n2, n)
    return (n - 1.0) * (g / n2) * np.outer(z, z) + g * np.eye(z.shape[0])


def sig_rate(z: np.ndarray, z_dot: np.ndarray, n: float, eps: float = 0.0) -> np.ndarray:
    """Time derivative of ``sig^n(z(t))``: ``(n-1)‖z‖^(n-3) z (zᵀż) + ‖z‖^(n-1) ż``."""
    n2 = float(z @ z) + eps * eps
    g = sig_gain(n2, n)
    return (n - 1.0) * (g / n2) * float(z @ z_dot) * z + g * z_dot


def sig_elementwise(z: np.ndarray, n: float) -> np.ndarray:
    """``|z_i|^n sign(z_i)`` per component: the classical (non-synchronising) power.

    One scalar ``**`` (the C library's ``pow``) per component, not numpy's array power: on
    AVX-512 machines numpy evaluates that with its own SIMD ``pow``, which differs from the C
    library's in the last bit for ~5 % of arguments, and the compiled loop (numba) calls the C
    library. Written this way both forms give the same bits (docs/decisions.md §21)."""
    out = np.empty(z.shape[0])
    for i in range(z.shape[0]):
        v = z[i]
        out[i] = abs(v) ** n * (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0))
    return out


def lemma3_settling_bound(kappa1: float, kappa2: float, r: float, s: float) -> float:
    """Upper bound of the settling time of ``ξ̇ = -κ1 sig^r(ξ) - κ2 sig^s(ξ)``.

    ``‖ξ‖`` obeys ``ẋ = -κ1 x^r - κ2 x^s``; the time to reach 0 from any x(0) is below
    ``1/(κ1(1-r)) + 1/(κ2(s-1))`` (PAPER_NOTES, Lemma 3).
    """
    if not (0.0 < r < 1.0 < s) or kappa1 <= 0.0 or kappa2 <= 0.0:
        raise ValueError(f"Lemma 3 needs 0 < r < 1 < s and κ > 0, got r={r}, s={s}, κ=({kappa1}, {kappa2})")
    return 1.0 / (kappa1 * (1.0 - r)) + 1.0 / (kappa2 * (s - 1.0))
