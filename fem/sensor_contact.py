"""Sensor-face boundary conditions: bonded, or frictionless unilateral (mortar) contact.

- ``bonded``: every sensor-face P2 node is held in all three components (glued to the load cell).
  One factorisation with those dofs eliminated serves every load.
- ``unilateral``: the load cell is a rigid frictionless plane that can push but not pull. Nodal
  constraints on P2 nodes do not work: a P2 vertex function integrates to zero over a triangle, so
  vertex reactions are ~0 or negative even under compression and an active set releases them
  spuriously. The constraint is therefore imposed weakly with P1 multipliers on the sensor face's
  vertices (a mortar formulation, Wohlmuth, Acta Numerica 2011): g_k = int psi_k u.n dA <= 0,
  multiplier lambda_k >= 0 (compressive force), lambda_k g_k = 0. With B_c[k, :] = int psi_k n.phi
  and K the stiffness with only the clamp supports, u = K^-1 (f - B_c^T lambda); the small dense
  complementarity problem for lambda (G = B_c K^-1 B_c^T, one factorisation plus one solve per
  sensor vertex, computed once) is solved by a primal-dual active set (Hintermueller, Ito &
  Kunisch, SIAM J. Optim. 13 (2002) 865) with a one-constraint-per-step fallback if a set repeats.
  Tangential motion at the sensor is free, so the clamp supports must hold the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skfem import BilinearForm, ElementTetP1, FacetBasis, asm

from .elastic_model import ElasticModel, Solution
from .errors import ConfigError, PatchError, SensorLiftOffError, SolverError
from .sensor_pressure import SensorFace

CONTACT_MODES = ("bonded", "unilateral")


@dataclass(frozen=True)
class ContactResult:
    solution: Solution
    active: np.ndarray  # (n_multipliers,) bool, True = in contact (all True when bonded)
    iterations: int
    multipliers_N: np.ndarray  # (n_multipliers,) compressive contact forces (empty when bonded)


@BilinearForm
def _mass(u, v, w):
    return u * v


class SensorContact:
    """Solver for one model, sensor face and set of clamp supports, in either contact mode."""

    def __init__(self, model: ElasticModel, sensor: SensorFace, support_dofs: np.ndarray):
        self.model = model
        self.sensor = sensor
        self.support_dofs = np.unique(np.asarray(support_dofs, dtype=np.int64))
        shared = np.intersect1d(self.support_dofs, sensor.dofs.ravel())
        if shared.size:
            raise PatchError(f"the supports and patch {sensor.patch!r} share {shared.size // 3 or 1} nodes; "
                             "a reaction there cannot be split between sensor and support")
        self._W = None

    # ------------------------------------------------------------------ unilateral set-up
    def _mortar(self) -> None:
        m, s = self.model, self.sensor
        mesh = m.patched.mesh
        facets = m.patch_facets(s.patch)
        fb1 = FacetBasis(mesh, ElementTetP1(), facets=facets, quadrature=s.fbasis.quadrature)
        mixed = asm(_mass, s.fbasis, fb1).tocsr()  # (n_vertices_all, n_scalar): rows psi_k, cols phi_j
        self.mult_vertices = np.unique(mesh.facets[:, facets])
        mixed = mixed[self.mult_vertices][:, s.nodes]  # (n_mult, n_sensor_nodes)
        Bc = np.zeros((len(self.mult_vertices), m.n_u))
        for c in range(3):
            Bc[:, s.dofs[:, c]] = mixed.toarray() * s.normal[c]
        self.Bc = Bc
        W = m.solve_many(self.support_dofs, Bc.T)  # (n_total, n_mult)
        self._W = W
        self.G = Bc @ W[: m.n_u]
        self.G = 0.5 * (self.G + self.G.T)

    # ------------------------------------------------------------------ solve
    def solve(self, load: np.ndarray, mode: str = "bonded", active0: np.ndarray | None = None,
              rel_tol: float = 1e-10, max_iter: int = 500) -> ContactResult:
        """Solve one load case.

        Args:
            load: (n_u,) nodal load vector, N.
            mode: ``bonded`` or ``unilateral``.
            active0: initial contact set (unilateral; default all in contact).

        Raises:
            SolverError: the active set did not settle, or the load lifts the body off the sensor.
        """
        if mode not in CONTACT_MODES:
            raise ConfigError(f"sensor contact mode = {mode!r}; choose one of {CONTACT_MODES}")
        m, s = self.model, self.sensor
        if mode == "bonded":
            sol = m.solve(np.concatenate([self.support_dofs, s.dofs.ravel()]), load)
            return ContactResult(sol, np.ones(len(s.nodes), bool), 1, np.zeros(0))
        if self._W is None:
            self._mortar()
        x0 = m.solve(self.support_dofs, load).x
        g0 = self.Bc @ x0[: m.n_u]  # normal gap functional without contact forces (positive = penetrating)
        n = len(g0)
        active = np.ones(n, bool) if active0 is None else np.asarray(active0, bool).copy()
        lam = np.zeros(n)
        seen: set[bytes] = set()
        single = False
        scale_g = max(np.abs(g0).max(), 1e-300)
        it = 0
        for _ in range(max_iter):
            it += 1
            seen.add(np.packbits(active).tobytes())
            lam[:] = 0.0
            if active.any():
                lam[active] = np.linalg.solve(self.G[np.ix_(active, active)], g0[active])
            g = g0 - self.G @ lam
            scale_l = max(np.abs(lam).max(), 1e-300)
            pull = np.where(active, -lam / scale_l, 0.0)
            pen = np.where(~active, g / scale_g, 0.0)
            worst = max(pull.max(), pen.max())
            if worst <= rel_tol:
                break
            if not single:
                new = (active & ~(pull > rel_tol)) | (pen > rel_tol)
                if np.packbits(new).tobytes() not in seen:
                    active = new
                    continue
                single = True
            if pull.max() >= pen.max():
                active[np.argmax(pull)] = False
            else:
                active[np.argmax(pen)] = True
        else:
            raise SolverError(f"unilateral sensor contact did not settle in {max_iter} active-set iterations")
        if not active.any():
            raise SensorLiftOffError("unilateral contact released the whole sensor face: the load lifts the body "
                              "off the sensor, so the sensor carries nothing")
        x = x0 - self._W @ lam
        f = np.zeros_like(x)
        f[: m.n_u] = load
        held = np.concatenate([self.support_dofs, s.dofs.ravel()])
        reaction = np.zeros(m.n_u)
        reaction[held] = (m.K @ x - f)[held]
        return ContactResult(Solution(x=x, reaction=reaction, load=np.asarray(load, float), constrained=held),
                             active, it, lam)
