"""Small dense linear algebra that rounds the same in the readable code and the compiled loop.

A closed-loop flight with actuators and the estimator is chaotic in its last bits: one ulp of
difference in one linear solve grows to percents of the wrench within five minutes (measured:
docs/decisions.md §21). The compiled loop (airship_fc.compiled) can only reproduce the
readable flight if every product and solve rounds alike in both. numpy's ``@`` and numba's
call the same BLAS kernels (bit-identical on every shape we use, tests/test_compiled.py) with
two exceptions: ``X.T @ X`` on one buffer, which numpy hands to ``dsyrk`` (:func:`gram` passes
a copy), and a one-row matrix times a vector, which numpy computes as a dot product
(:func:`matvec` does so in both). ``numpy.linalg.solve`` calls numpy's own LAPACK build, numba's the one scipy ships:
:func:`solve` calls scipy's ``dgesv`` here, and the compiled loop numba's ``np.linalg.solve``
(:func:`solve_compiled`), the same routine of the same library. And the same layouts: numpy
keeps a Fortran-ordered operand's order through element-wise arithmetic, numba makes C-ordered
results, and BLAS sums a transposed product in another order: the matrices the shared
functions multiply are made C-contiguous where they are built.
"""

from __future__ import annotations

import numpy as np

_DGESV = []


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x`` with ``A x = b`` (LU with partial pivoting: LAPACK ``dgesv`` of scipy's LAPACK);
    ``b`` a vector or a matrix of right-hand sides."""
    if not _DGESV:
        from scipy.linalg.lapack import dgesv  # here: scipy.linalg takes 0.1 s to import

        _DGESV.append(dgesv)
    _, _, x, info = _DGESV[0](A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (dgesv info {info})")
    return x


def solve_compiled(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`solve` as the compiled loop runs it (numba's ``np.linalg.solve`` is scipy's ``dgesv``)."""
    return np.linalg.solve(A, b)


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M @ v`` (M C-contiguous): for a one-row ``M`` as the dot product of its row, which is
    what numpy's ``@`` does there (``ddot``) and numba's does not (``dgemv``)."""
    if M.shape[0] == 1:
        out = np.empty(1)
        out[0] = np.dot(M[0], v)
        return out
    return M @ v


def gram(A: np.ndarray) -> np.ndarray:
    """``Aᵀ A`` by a general product (``dgemm``), not numpy's symmetric ``dsyrk``."""
    return A.T @ A.copy()
