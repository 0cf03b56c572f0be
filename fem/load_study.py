"""The fingertip load study: mesh once, then fingertip and fingerpad loads 0..F_max in both
sensor-contact modes, with the per-load quantities of the report.

Supports (documented choice; the CAD's patch roles say the same):
- ``sensor_face`` -- the column foot on the load button: bonded, or frictionless unilateral.
- ``clamp_support`` -- the root underside resting on the sensor seat, clamped by the seat/clamp
  stack: held in all three components (the seat is PLA/metal, ~100x stiffer than the body).
- ``panel_left`` / ``panel_right`` face the side panels across a clearance gap, so they carry
  nothing in this linear model; the study reports the largest lateral displacement of those faces
  so that a reader can see whether the gap would close.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fingertip_cad.fem_contract import LOAD_PATCHES, PANEL_PATCHES, SENSOR_PATCH, SUPPORT_PATCHES
from tacbase.progress import progress as progress_bar

from .boundary_patches import PatchedMesh, transfer_patches
from .elastic_model import ElasticForms, ElasticModel
from .errors import ConfigError
from .materials import PRESETS, Material, material_preset
from .sensor_contact import CONTACT_MODES, SensorContact
from .sensor_pressure import SensorFace, weighted_percentile
from .surface_model import SurfaceModel
from .tet_mesher import LocalRefinement, MeshSettings, TetMesh, tetrahedralize

LOAD_MODES = LOAD_PATCHES  # the load cases are the contract's load patches


@dataclass(frozen=True)
class StudyConfig:
    """Load-study settings.

    Attributes:
        material: preset name (see :data:`fem.materials.PRESETS`) or a :class:`Material`.
        edge_length_mm: target tet edge length in mm (> 0).
        sensor_edge_length_mm: finer target edge length in a ball around the sensor face (mm), or None
            for a uniform size; the sensor face is small (a 4 mm button) and carries the result.
        max_load_N: largest applied load in N (> 0).
        n_steps: number of load values from 0 to max_load_N inclusive (>= 11).
        support_patches: patches held in all components besides the sensor face.
        panel_patches: patches facing the side panels (not supported; displacement reported).
        report_contact: contact mode of the contract's ``modes`` block (``unilateral`` or ``bonded``).
        formulation: ``auto``, ``P2`` or ``P2P1``.
        solver: ``auto``, ``pardiso`` or ``superlu``.
        mesh_timeout_s: hard limit for the mesher child process in s.
        mesh_envelope_rel: fTetWild surface envelope relative to the bounding-box diagonal; 1e-3 (the report)
            keeps the tet surface within ~0.03 mm of the CAD, 3e-3 meshes the fingertip ~4x faster (sweeps, tests).
        mesh_seed: fTetWild seed (int >= 0) for a reproducible mesh, or None for the mesher's own random seeding
            (see :attr:`fem.tet_mesher.MeshSettings.seed`).
    """

    material: str | Material = "tpu_95a"
    edge_length_mm: float = 1.5
    sensor_edge_length_mm: float | None = 0.5
    max_load_N: float = 10.0
    n_steps: int = 11
    support_patches: tuple[str, ...] = SUPPORT_PATCHES
    panel_patches: tuple[str, ...] = PANEL_PATCHES
    sensor_patch: str = SENSOR_PATCH
    report_contact: str = "unilateral"
    formulation: str = "auto"
    solver: str = "auto"
    mesh_timeout_s: float = 180.0
    mesh_envelope_rel: float = 1e-3
    mesh_seed: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.material, str) and self.material not in PRESETS:
            raise ConfigError(f"StudyConfig.material = {self.material!r}; choose one of {sorted(PRESETS)}")
        if not self.max_load_N > 0:
            raise ConfigError(f"StudyConfig.max_load_N = {self.max_load_N!r}; need > 0 N")
        if int(self.n_steps) != self.n_steps or self.n_steps < 11:
            raise ConfigError(f"StudyConfig.n_steps = {self.n_steps!r}; need an integer >= 11")
        if self.report_contact not in CONTACT_MODES:
            raise ConfigError(f"StudyConfig.report_contact = {self.report_contact!r}; choose one of "
                              f"{CONTACT_MODES}")
        MeshSettings(edge_length_mm=self.edge_length_mm, timeout_s=self.mesh_timeout_s,
                     envelope_rel=self.mesh_envelope_rel, seed=self.mesh_seed)  # validates all four
        if self.sensor_edge_length_mm is not None and not self.sensor_edge_length_mm > 0:
            raise ConfigError(f"StudyConfig.sensor_edge_length_mm = {self.sensor_edge_length_mm!r}; need > 0 mm "
                              "or None")

    @property
    def material_obj(self) -> Material:
        """The :class:`Material` the study uses (the preset resolved)."""
        return material_preset(self.material) if isinstance(self.material, str) else self.material

    @property
    def loads_N(self) -> np.ndarray:
        """(n_steps,) applied loads in N, 0 to max_load_N inclusive."""
        return np.linspace(0.0, self.max_load_N, int(self.n_steps))


@dataclass
class ModeSeries:
    """Per-load results of one load patch in one contact mode (lists over loads_N)."""

    loads_N: list[float] = field(default_factory=list)
    sensor_force_N: list[float] = field(default_factory=list)
    sensor_pressure_mean_kPa: list[float] = field(default_factory=list)
    sensor_pressure_peak_kPa: list[float] = field(default_factory=list)
    sensor_pressure_p95_kPa: list[float] = field(default_factory=list)
    sensor_tension_fraction: list[float] = field(default_factory=list)
    max_displacement_mm: list[float] = field(default_factory=list)
    von_mises_max_kPa: list[float] = field(default_factory=list)
    von_mises_p95_kPa: list[float] = field(default_factory=list)
    equilibrium_error: list[float] = field(default_factory=list)
    load_fraction_to_sensor: list[float] = field(default_factory=list)
    support_reaction_N: list[list[float]] = field(default_factory=list)
    sensor_reaction_N: list[list[float]] = field(default_factory=list)
    panel_lateral_displacement_mm: list[float] = field(default_factory=list)
    contact_area_fraction: list[float] = field(default_factory=list)
    active_set_iterations: list[int] = field(default_factory=list)

    def fit(self, key: str = "sensor_pressure_mean_kPa") -> tuple[float, float, float]:
        """Least-squares line through the origin-free data: (slope per N, intercept, R^2)."""
        x = np.asarray(self.loads_N)
        y = np.asarray(getattr(self, key))
        A = np.vstack([x, np.ones_like(x)]).T
        (slope, icpt), *_ = np.linalg.lstsq(A, y, rcond=None)
        ss_res = float(((y - A @ [slope, icpt]) ** 2).sum())
        ss_tot = float(((y - y.mean()) ** 2).sum())
        return float(slope), float(icpt), 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0


@dataclass
class StudyResult:
    config: StudyConfig
    material: Material
    patched: PatchedMesh
    model: ElasticModel
    sensor: SensorFace
    series: dict[tuple[str, str], ModeSeries]  # (load_mode, contact_mode) -> series
    fields: dict[tuple[str, str, float], dict[str, np.ndarray]]  # per-load nodal/cell fields
    timings_s: dict[str, float]


def _cell_mean(vm: np.ndarray, dx: np.ndarray) -> np.ndarray:
    return (vm * dx).sum(axis=1) / dx.sum(axis=1)


def mesh_settings(surface: SurfaceModel, cfg: StudyConfig) -> MeshSettings:
    """Mesher settings of a study: global size, plus a finer ball around the sensor face."""
    refinement = None
    if cfg.sensor_edge_length_mm is not None and cfg.sensor_patch in surface.patches:
        tm = surface.trimesh
        f = surface.patches[cfg.sensor_patch]
        centre = tm.triangles_center[f].mean(axis=0)
        radius = float(np.linalg.norm(tm.vertices[tm.faces[f]].reshape(-1, 3) - centre, axis=1).max())
        refinement = LocalRefinement(tuple(float(c) for c in centre), 1.2 * radius,
                                     min(cfg.sensor_edge_length_mm, cfg.edge_length_mm))
    return MeshSettings(edge_length_mm=cfg.edge_length_mm, timeout_s=cfg.mesh_timeout_s,
                        envelope_rel=cfg.mesh_envelope_rel, refinement=refinement, seed=cfg.mesh_seed)


def build_model(surface: SurfaceModel, cfg: StudyConfig, tet: TetMesh | None = None,
                forms: ElasticForms | None = None) -> tuple[PatchedMesh, ElasticModel, float]:
    """Mesh (unless ``tet`` or ``forms`` is given), transfer patches and assemble; returns the mesh-stage time too.

    ``forms`` (from an earlier study on the same mesh, e.g. another material) carries the patched mesh and its
    material-free matrices, so nothing is meshed, transferred or assembled again.
    """
    t0 = time.perf_counter()
    if forms is not None:
        patched = forms.patched
    else:
        if tet is None:
            tet = tetrahedralize(surface.vertices_mm, surface.faces, mesh_settings(surface, cfg))
        required = (cfg.sensor_patch, *LOAD_MODES, *cfg.support_patches)
        patched = transfer_patches(surface, tet, required=required)
    mesh_s = time.perf_counter() - t0
    model = ElasticModel(patched, cfg.material_obj, formulation=cfg.formulation, solver=cfg.solver, forms=forms)
    return patched, model, mesh_s


def run_study(surface: SurfaceModel, cfg: StudyConfig | None = None, progress: bool = True,
              keep_fields: bool = True, load_modes: tuple[str, ...] = LOAD_MODES,
              contact_modes: tuple[str, ...] = CONTACT_MODES, loads_N=None,
              tet: TetMesh | None = None, forms: ElasticForms | None = None) -> StudyResult:
    """Mesh ``surface`` and run every (load patch, contact mode, load) case.

    ``loads_N`` overrides ``cfg.loads_N`` (the convergence study only needs the largest load);
    ``tet`` is a mesh made beforehand with :func:`mesh_settings` (e.g. several sizes concurrently);
    ``forms`` is ``result.model.forms`` of an earlier study on the same mesh (another material): its mesh and
    material-free matrices are reused (see :func:`build_model`).
    """
    cfg = cfg or StudyConfig()
    t_start = time.perf_counter()
    patched, model, mesh_s = build_model(surface, cfg, tet, forms)
    if tet is not None and forms is None:
        mesh_s += tet.mesh_time_s
    sensor = SensorFace(model, cfg.sensor_patch)
    support = model.patch_dofs(list(cfg.support_patches))
    contact = SensorContact(model, sensor, support)
    panel_nodes = {p: model.patch_scalar_nodes(p) for p in cfg.panel_patches if p in (patched.mesh.boundaries or {})}
    panel_axis = {p: model.patch_normal(p) for p in panel_nodes}
    series: dict[tuple[str, str], ModeSeries] = {}
    fields: dict[tuple[str, str, float], dict[str, np.ndarray]] = {}
    cases = [(lm, cm) for lm in load_modes for cm in contact_modes]
    loads = np.asarray(cfg.loads_N if loads_N is None else loads_N, dtype=float)
    bar = progress_bar(total=len(cases) * len(loads), desc="fem load cases", unit="case", quiet=not progress)
    unit_loads = {lm: model.traction_load(lm, 1.0) for lm in load_modes}
    for lm, cm in cases:
        s = ModeSeries()
        active = None
        for F in loads:
            load = unit_loads[lm] * F
            if F == 0.0:
                res_sol = None
            else:
                res = contact.solve(load, cm, active0=active)
                active = res.active if cm == "unilateral" else None
                res_sol = res.solution
            if res_sol is None:  # zero load: the exact solution is zero, no solve needed
                s.loads_N.append(0.0)
                s.sensor_force_N.append(0.0)
                s.sensor_pressure_mean_kPa.append(0.0)
                s.sensor_pressure_peak_kPa.append(0.0)
                s.sensor_pressure_p95_kPa.append(0.0)
                s.sensor_tension_fraction.append(0.0)
                s.max_displacement_mm.append(0.0)
                s.von_mises_max_kPa.append(0.0)
                s.von_mises_p95_kPa.append(0.0)
                s.equilibrium_error.append(0.0)
                s.load_fraction_to_sensor.append(float("nan"))
                s.support_reaction_N.append([0.0, 0.0, 0.0])
                s.sensor_reaction_N.append([0.0, 0.0, 0.0])
                s.panel_lateral_displacement_mm.append(0.0)
                s.contact_area_fraction.append(1.0)
                s.active_set_iterations.append(0)
                bar.update(1)
                continue
            pr = sensor.recover(res_sol)
            u_nodes = model.displacement_nodes(res_sol)
            vm, dx = model.von_mises_qp(res_sol)
            s.loads_N.append(float(F))
            s.sensor_force_N.append(pr.force_N)
            s.sensor_pressure_mean_kPa.append(pr.mean_MPa * 1e3)
            s.sensor_pressure_peak_kPa.append(pr.peak_MPa * 1e3)
            s.sensor_pressure_p95_kPa.append(pr.p95_MPa * 1e3)
            s.sensor_tension_fraction.append(pr.tension_area_fraction)
            s.max_displacement_mm.append(float(np.linalg.norm(u_nodes, axis=1).max()))
            s.von_mises_max_kPa.append(float(vm.max() * 1e3))
            s.von_mises_p95_kPa.append(weighted_percentile(vm, dx, 95.0) * 1e3)
            s.equilibrium_error.append(model.equilibrium_error(res_sol))
            s.load_fraction_to_sensor.append(pr.force_N / float(F))
            s.support_reaction_N.append(model.resultant(res_sol.reaction, support).tolist())
            s.sensor_reaction_N.append(pr.reaction_N.tolist())
            lat = [float(np.abs(u_nodes[n] @ panel_axis[p]).max()) for p, n in panel_nodes.items()]
            s.panel_lateral_displacement_mm.append(max(lat) if lat else 0.0)
            s.contact_area_fraction.append(float(res.active.mean()))
            s.active_set_iterations.append(int(res.iterations))
            if keep_fields:
                nv = patched.mesh.p.shape[1]
                vm_cell = _cell_mean(vm, dx)
                p_nodes = np.zeros(model.basis_s.N)
                p_nodes[sensor.nodes] = pr.nodal_MPa
                fields[(lm, cm, float(F))] = {
                    "displacement_mm": u_nodes[:nv].astype(np.float32),
                    "von_mises_kPa": (vm_cell * 1e3).astype(np.float32),
                    "sensor_pressure_kPa": (p_nodes[:nv] * 1e3).astype(np.float32),
                }
            bar.update(1)
        series[(lm, cm)] = s
    bar.close()
    t = model.timings
    timings = {
        "mesh": mesh_s, "mesh_child_process": patched.tet.mesh_time_s, "assembly": t.assembly_s,
        "factorisation": t.factorisation_s, "solve": t.solve_s, "n_factorisations": t.n_factorisations,
        "n_solves": t.n_solves, "study_total": time.perf_counter() - t_start,
    }
    return StudyResult(cfg, cfg.material_obj, patched, model, sensor, series, fields, timings)
