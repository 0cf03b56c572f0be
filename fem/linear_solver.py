"""Sparse direct factorisation of the reduced stiffness matrix, factor once / solve many.

Backends:
- ``pardiso``: Intel MKL PARDISO through ``pypardiso`` (Intel Simplified Software Licence, freely
  redistributable), symmetric indefinite mode (mtype -2), which covers both the SPD P2 matrix and
  the symmetric quasi-definite Taylor-Hood saddle-point matrix [[A, B^T], [B, -C]]. Measured here
  on a 38k-dof P2 system: ~5 s against ~40 s for SuperLU.
- ``superlu``: scipy's SuperLU (``splu``), always available, used when pypardiso is not installed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .errors import SolverError

try:  # optional accelerator
    import pypardiso as _pypardiso
except ImportError:  # pragma: no cover - depends on the environment
    _pypardiso = None

SOLVERS = ("auto", "pardiso", "superlu")


def available_solver(choice: str = "auto") -> str:
    """The solver `choice` resolves to (``pardiso`` or ``superlu``); SolverError if unknown or not installed."""
    if choice not in SOLVERS:
        raise SolverError(f"linear solver {choice!r}; choose one of {SOLVERS}")
    if choice == "auto":
        return "pardiso" if _pypardiso is not None else "superlu"
    if choice == "pardiso" and _pypardiso is None:
        raise SolverError("linear solver 'pardiso' needs pypardiso (pip install pypardiso)")
    return choice


class Factorisation:
    """Factorised symmetric matrix; ``solve(b)`` accepts (n,) or (n, k) right-hand sides."""

    def __init__(self, A: sp.spmatrix, backend: str = "auto"):
        self.backend = available_solver(backend)
        self.n = A.shape[0]
        try:
            if self.backend == "pardiso":
                self._A = sp.triu(A, format="csr")
                self._A.sort_indices()
                self._ps = _pypardiso.PyPardisoSolver(mtype=-2)
                self._ps.factorize(self._A)
            else:
                # symmetric mode + no pivoting keeps the symmetric fill-reducing ordering; valid for
                # SPD and for quasi-definite matrices, which have an LDL^T for every symmetric ordering
                self._lu = splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
        except (RuntimeError, ValueError) as exc:
            raise SolverError(f"factorisation ({self.backend}) of the {self.n}-dof system failed: {exc} "
                              "(is the body supported against rigid motion?)") from exc

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x with A x = b for b (n,) or (n, k); SolverError on non-finite values."""
        if self.backend == "pardiso":
            x = self._ps.solve(self._A, np.ascontiguousarray(b))
        else:
            x = self._lu.solve(b)
        if not np.all(np.isfinite(x)):
            raise SolverError(f"{self.backend} solve returned non-finite values (singular stiffness?)")
        return x
