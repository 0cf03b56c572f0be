"""Small-strain linear elasticity on a patched tet mesh, assembled with scikit-fem.

Formulations (units mm, N, MPa):

- ``P2``: displacement-only quadratic tets, ``a(u, v) = int sigma(u) : eps(v) dV`` with
  ``sigma = 2 mu eps + lambda tr(eps) I`` (skfem.models.elasticity.linear_elasticity).
- ``P2P1``: Taylor-Hood u-p for nearly incompressible material, ``p = -lambda div u``:
  ``int 2 mu eps(u):eps(v) - p div v = int t.v dA`` and ``int -q div u - p q / lambda = 0``;
  stable (inf-sup) and free of volumetric locking as nu -> 0.5.

Supports are homogeneous Dirichlet conditions on named patches (all three components). Each set of
constrained dofs is factorised once with SuperLU (scipy ``splu``) and cached, so every load case --
and every unilateral-contact iteration that returns to a known active set -- is one pair of
triangular solves.

Both bilinear forms are linear in the Lame parameters, ``a = 2 mu int eps:eps + lambda int div div`` (P2) and
``A = 2 mu int eps:eps``, ``C = int p q / lambda`` (P2P1), so :class:`ElasticForms` assembles the
material-free matrices of a mesh once and every material on that mesh (a design sweep's materials) is a
linear combination of them, not a new assembly.

Reactions are the consistent nodal forces ``r = K x - f`` (force the supports exert on the body).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from skfem import (
    Basis,
    BilinearForm,
    ElementTetP1,
    ElementTetP2,
    ElementVector,
    FacetBasis,
    LinearForm,
    asm,
)
from skfem.helpers import ddot, div, sym_grad

from .boundary_patches import PatchedMesh
from .errors import ConfigError, PatchError, SolverError
from .linear_solver import Factorisation, available_solver
from .materials import Material

FORMULATIONS = ("auto", "P2", "P2P1")


@dataclass
class Timings:
    """Accumulated wall times in seconds."""

    assembly_s: float = 0.0
    factorisation_s: float = 0.0
    solve_s: float = 0.0
    n_factorisations: int = 0
    n_solves: int = 0


@dataclass(frozen=True, eq=False)
class Solution:
    """One solved load case.

    Attributes:
        x: full solution vector (displacement dofs, then pressure dofs for P2P1).
        reaction: (n_u,) consistent reaction ``K x - f`` on displacement dofs (N), zero off supports.
        load: (n_u,) load vector (N).
        constrained: sorted displacement dofs held at zero.
    """

    x: np.ndarray
    reaction: np.ndarray
    load: np.ndarray
    constrained: np.ndarray


@BilinearForm
def _strain(u, v, w):
    return 2.0 * ddot(sym_grad(u), sym_grad(v))


@BilinearForm
def _divergence(u, v, w):
    return div(u) * div(v)


@BilinearForm
def _coupling(u, q, w):
    return -q * div(u)


@BilinearForm
def _pressure_mass(p, q, w):
    return p * q


class ElasticForms:
    """The material-free part of elasticity on one patched mesh: P2 bases and unit matrices, assembled on first use.

    ``matrix(name)`` for ``strain`` (int 2 eps(u):eps(v), n_u x n_u), ``divergence`` (int div u div v),
    ``coupling`` (-int q div u, n_p x n_u) and ``pressure_mass`` (int p q, n_p x n_p); ``assembly_s`` is the
    time spent assembling them (s).
    """

    def __init__(self, patched: PatchedMesh):
        t0 = time.perf_counter()
        self.patched = patched
        mesh = patched.mesh
        # order 2 integrates every form here exactly on affine tets (grad P2 is P1, P1 x P1 = P2)
        self.basis_u = Basis(mesh, ElementVector(ElementTetP2()), intorder=2)
        self.basis_s = Basis(mesh, ElementTetP2(), quadrature=self.basis_u.quadrature)
        self._basis_p = None
        self._matrices: dict[str, sp.csr_matrix] = {}
        self.assembly_s = time.perf_counter() - t0

    @property
    def basis_p(self) -> Basis:
        """P1 pressure basis (Taylor-Hood)."""
        if self._basis_p is None:
            self._basis_p = Basis(self.patched.mesh, ElementTetP1(), quadrature=self.basis_u.quadrature)
        return self._basis_p

    def matrix(self, name: str) -> sp.csr_matrix:
        """One unit matrix (see the class docstring), assembled once."""
        if name not in self._matrices:
            t0 = time.perf_counter()
            if name == "strain":
                m = asm(_strain, self.basis_u)
            elif name == "divergence":
                m = asm(_divergence, self.basis_u)
            elif name == "coupling":
                m = asm(_coupling, self.basis_u, self.basis_p)
            elif name == "pressure_mass":
                m = asm(_pressure_mass, self.basis_p)
            else:
                raise ConfigError(f"ElasticForms.matrix({name!r}); choose strain, divergence, coupling or "
                                  "pressure_mass")
            self._matrices[name] = m.tocsr()
            self.assembly_s += time.perf_counter() - t0
        return self._matrices[name]


@dataclass(eq=False)
class ElasticModel:
    """Assembled elasticity problem on a :class:`PatchedMesh`.

    Args:
        patched: mesh with named boundary patches.
        material: linear-elastic material.
        formulation: ``"auto"`` (P2P1 when nu >= 0.49, else P2), ``"P2"`` or ``"P2P1"``.
        solver: ``"auto"``, ``"pardiso"`` or ``"superlu"`` (see :mod:`fem.linear_solver`).
        forms: the mesh's material-free matrices, shared by the models of several materials on one mesh
            (made here when None).
    """

    patched: PatchedMesh
    material: Material
    formulation: str = "auto"
    solver: str = "auto"
    timings: Timings = field(default_factory=Timings)
    forms: ElasticForms | None = None

    def __post_init__(self) -> None:
        if self.formulation not in FORMULATIONS:
            raise ConfigError(f"formulation = {self.formulation!r}; choose one of {FORMULATIONS}")
        if self.formulation == "auto":
            self.formulation = "P2P1" if self.material.needs_mixed_formulation else "P2"
        self.solver = available_solver(self.solver)
        t0 = time.perf_counter()
        if self.forms is None:
            self.forms = ElasticForms(self.patched)
        elif self.forms.patched is not self.patched:
            raise ConfigError("ElasticModel: the shared forms belong to another mesh")
        forms = self.forms
        self.basis_u, self.basis_s = forms.basis_u, forms.basis_s
        lam, mu = self.material.lame_lambda_MPa, self.material.shear_modulus_MPa
        self.n_u = self.basis_u.N
        if self.formulation == "P2":
            # = asm(skfem.models.elasticity.linear_elasticity(lam, mu)), as a combination of the unit forms
            self.K = (mu * forms.matrix("strain") + lam * forms.matrix("divergence")).tocsr()
            self.n_p = 0
        else:
            self.basis_p = forms.basis_p
            A = mu * forms.matrix("strain")
            B = forms.matrix("coupling")
            C = forms.matrix("pressure_mass") / lam
            self.n_p = self.basis_p.N
            self.K = sp.bmat([[A, B.T], [B, -C]], format="csr")
        # scalar P2 dof j <-> vector dofs vec_of_scalar[j, :] (x, y, z components)
        self.vec_of_scalar = np.zeros((self.basis_s.N, 3), dtype=np.int64)
        self.vec_of_scalar[self.basis_s.nodal_dofs[0]] = self.basis_u.nodal_dofs.T
        self.vec_of_scalar[self.basis_s.edge_dofs[0]] = self.basis_u.edge_dofs.T
        self.component = np.zeros(self.n_u, dtype=np.int64)
        for c in range(3):
            self.component[self.vec_of_scalar[:, c]] = c
        self.node_xyz = self.basis_s.doflocs.T  # (n_scalar, 3) P2 node positions
        self._lu_cache: dict[bytes, tuple[np.ndarray, object]] = {}
        # includes the unit forms this model made the shared forms assemble, not those earlier models paid for
        self.timings.assembly_s += time.perf_counter() - t0

    # ------------------------------------------------------------------ geometry helpers
    def patch_facets(self, name: str) -> np.ndarray:
        """Boundary-facet indices (n,) int of patch `name` on the tet mesh; PatchError if it is not there."""
        try:
            return self.patched.mesh.boundaries[name]
        except (KeyError, TypeError):
            have = sorted(self.patched.mesh.boundaries or {})
            raise PatchError(f"patch {name!r} is not on the tet mesh (have {have})") from None

    def patch_scalar_nodes(self, name: str) -> np.ndarray:
        """Scalar P2 dofs (vertices and edge midpoints) on patch ``name``, sorted."""
        return np.sort(self.basis_s.get_dofs(self.patch_facets(name)).flatten())

    def patch_dofs(self, names) -> np.ndarray:
        """Sorted vector displacement dofs (n,) int of the patch(es) `names` (a name or a list of names)."""
        if isinstance(names, str):
            names = [names]
        if not names:
            return np.zeros(0, dtype=np.int64)
        return np.unique(np.concatenate([self.vec_of_scalar[self.patch_scalar_nodes(n)].ravel() for n in names]))

    def patch_area_mm2(self, name: str) -> float:
        """Area of patch `name` on the tet mesh, mm^2."""
        return float(self.patched.patch_area_mm2[name])

    def patch_normal(self, name: str) -> np.ndarray:
        """Area-weighted mean outward unit normal of a patch on the tet mesh."""
        f = self.patch_facets(name)
        p = self.patched.mesh.p.T
        tri = p[self.patched.mesh.facets[:, f].T]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        n = (self.patched.facet_normals[f] * area[:, None]).sum(axis=0)
        return n / np.linalg.norm(n)

    # ------------------------------------------------------------------ loads
    def traction_load(self, name: str, force_N: float, direction: np.ndarray | None = None) -> np.ndarray:
        """Uniform traction on patch ``name`` whose resultant is ``force_N`` along ``direction``.

        Default direction is the patch's inward mean normal (pressing on it). Returns (n_u,) N.
        """
        d = -self.patch_normal(name) if direction is None else np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        t = d * force_N / self.patch_area_mm2(name)  # MPa
        fb = FacetBasis(self.patched.mesh, self.basis_u.elem, facets=self.patch_facets(name))

        @LinearForm
        def traction(v, w):
            return t[0] * v[0] + t[1] * v[1] + t[2] * v[2]

        t0 = time.perf_counter()
        f = asm(traction, fb)
        self.timings.assembly_s += time.perf_counter() - t0
        return f

    # ------------------------------------------------------------------ solve
    def solve(self, constrained: np.ndarray, load: np.ndarray,
              prescribed: np.ndarray | None = None) -> Solution:
        """Solve ``K x = f`` with displacement dofs ``constrained`` held at ``prescribed`` (default 0).

        Args:
            constrained: displacement dof indices (< n_u).
            load: (n_u,) nodal load vector in N.
            prescribed: (len(constrained),) prescribed values in mm, or None for zero.
        """
        constrained = np.unique(np.asarray(constrained, dtype=np.int64))
        free, lu = self._factor(constrained)
        t0 = time.perf_counter()
        f = np.zeros(self.K.shape[0])
        f[: self.n_u] = load
        x = np.zeros(self.K.shape[0])
        if prescribed is not None:
            x[constrained] = prescribed
        rhs = f[free] - self.K[free][:, constrained] @ x[constrained] if prescribed is not None else f[free]
        x[free] = lu.solve(rhs)
        if not np.all(np.isfinite(x)):
            raise SolverError("linear solve produced non-finite displacements")
        reaction = (self.K @ x - f)[: self.n_u]
        reaction[np.setdiff1d(np.arange(self.n_u), constrained)] = 0.0  # solver residual on free dofs
        self.timings.solve_s += time.perf_counter() - t0
        self.timings.n_solves += 1
        return Solution(x=x, reaction=reaction, load=np.asarray(load, float), constrained=constrained)

    def solve_many(self, constrained: np.ndarray, loads: np.ndarray) -> np.ndarray:
        """Solve for several load vectors at once: (n_u, k) loads -> (n_total, k) solutions."""
        constrained = np.unique(np.asarray(constrained, dtype=np.int64))
        free, lu = self._factor(constrained)
        t0 = time.perf_counter()
        F = np.zeros((self.K.shape[0], loads.shape[1]))
        F[: self.n_u] = loads
        X = np.zeros_like(F)
        X[free] = lu.solve(F[free])
        self.timings.solve_s += time.perf_counter() - t0
        self.timings.n_solves += loads.shape[1]
        return X

    def _factor(self, constrained: np.ndarray):
        key = constrained.tobytes()
        if key not in self._lu_cache:
            t0 = time.perf_counter()
            free = np.setdiff1d(np.arange(self.K.shape[0]), constrained)
            lu = Factorisation(self.K[free][:, free], self.solver)
            self.timings.factorisation_s += time.perf_counter() - t0
            self.timings.n_factorisations += 1
            self._lu_cache[key] = (free, lu)
        return self._lu_cache[key]

    def clear_factorisations(self) -> None:
        """Drop the cached factorisations (memory: one sparse LU per constrained-dof set)."""
        self._lu_cache.clear()

    # ------------------------------------------------------------------ post-processing
    def displacement_nodes(self, sol: Solution) -> np.ndarray:
        """(n_scalar, 3) displacement at every P2 node (vertices first, then edges) in mm."""
        return sol.x[self.vec_of_scalar]

    def von_mises_qp(self, sol: Solution) -> tuple[np.ndarray, np.ndarray]:
        """von Mises stress (MPa) at quadrature points and their volume weights, both (n_tets, n_qp).

        Only the deviatoric stress 2 mu dev(eps) enters von Mises, so it is the same expression for
        P2 and for P2P1 (whose pressure unknown only carries the hydrostatic part).
        """
        u = self.basis_u.interpolate(sol.x[: self.n_u])
        eps = sym_grad(u)
        tr = eps[0, 0] + eps[1, 1] + eps[2, 2]
        dev = eps - np.eye(3)[:, :, None, None] * (tr / 3.0)
        s2 = np.einsum("ij...,ij...->...", dev, dev)
        vm = 2.0 * self.material.shear_modulus_MPa * np.sqrt(1.5 * s2)
        return vm, self.basis_u.dx

    def equilibrium_error(self, sol: Solution) -> float:
        """|sum of reactions + applied force| / |applied force| (vector sums over all dofs)."""
        R = np.array([sol.reaction[self.component == c].sum() for c in range(3)])
        F = np.array([sol.load[self.component == c].sum() for c in range(3)])
        return float(np.linalg.norm(R + F) / max(np.linalg.norm(F), 1e-300))

    def resultant(self, vec: np.ndarray, dofs: np.ndarray | None = None) -> np.ndarray:
        """Vector sum (3,) of a nodal force vector, optionally restricted to ``dofs``."""
        mask = np.zeros(self.n_u, bool)
        if dofs is None:
            mask[:] = True
        else:
            mask[dofs] = True
        return np.array([vec[mask & (self.component == c)].sum() for c in range(3)])


def support_dofs(model: ElasticModel, patches: Mapping[str, str] | tuple[str, ...]) -> np.ndarray:
    """All displacement dofs of the named (fully fixed) support patches."""
    names = list(patches)
    return model.patch_dofs(names)
