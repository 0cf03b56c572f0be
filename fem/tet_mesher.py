"""Tetrahedral meshing behind one interface, run in a killable child process.

Backends and licences (the toolkit itself is Apache-2.0, so the default must not be copyleft):

- ``ftetwild`` (default): fTetWild through the ``pytetwild`` wheel, MPL-2.0 (file-level copyleft only,
  compatible with distributing an Apache-2.0 toolkit next to it). It is robust to imperfect input
  (envelope-based), gives well-shaped tets, and is already a project dependency.
- ``tetgen``: TetGen through the ``tetgen`` wheel, AGPL-3.0 -- optional extra, never imported unless
  chosen.
- ``gmsh``: Gmsh through the ``gmsh`` wheel, GPL-2.0+ -- optional extra, never imported unless chosen.

Why a child process: a mesher is native code that can hang inside C++ (gmsh was seen running for
more than 10 minutes on a smoothed manifold3d surface and ignoring SIGTERM). The parent waits on a
pipe with a deadline, then SIGKILLs the child, which no native loop can ignore. ``spawn`` (not fork)
keeps the child free of the parent's threads and locks.
"""

from __future__ import annotations

import importlib
import importlib.util
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, MesherError, MesherTimeoutError, SizeLimitError
from .tet_quality import radius_ratio, signed_volumes

BACKENDS = ("ftetwild", "tetgen", "gmsh")

# Size limits, checked before a child is started. The tet count is estimated as volume / (volume of a regular
# tet of the target edge), which matched fTetWild's count to 1% on the default body (10 941 estimated, 10 956
# made at 1.5 mm with 0.5 mm at the sensor). A P2 tet adds ~4.7 dofs, so 100 000 tets is ~0.5 M dofs, about
# what a sparse direct factorisation of 3-D elasticity handles in a few GB.
MAX_ESTIMATED_TETS = 100_000
MAX_SIZING_GRID_POINTS = 2_000_000  # fTetWild background grid of a LocalRefinement
# the spawned child must say it started within this long (interpreter start and numpy import, under load)
CHILD_START_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class LocalRefinement:
    """Finer target edge length inside a ball (e.g. around the small sensor face).

    Attributes:
        center_mm: (x, y, z) centre of the ball in mm.
        radius_mm: radius inside which ``edge_length_mm`` applies (> 0); the size grades linearly back
            to the global edge length over one more radius.
        edge_length_mm: target edge length inside the ball in mm (> 0).
    """

    center_mm: tuple[float, float, float]
    radius_mm: float
    edge_length_mm: float

    def __post_init__(self) -> None:
        if len(self.center_mm) != 3 or not all(np.isfinite(self.center_mm)):
            raise ConfigError(f"LocalRefinement.center_mm = {self.center_mm!r}; need three finite numbers")
        if not self.radius_mm > 0:
            raise ConfigError(f"LocalRefinement.radius_mm = {self.radius_mm!r}; need > 0 mm")
        if not self.edge_length_mm > 0:
            raise ConfigError(f"LocalRefinement.edge_length_mm = {self.edge_length_mm!r}; need > 0 mm")


@dataclass(frozen=True)
class MeshSettings:
    """Tet mesher settings.

    Attributes:
        edge_length_mm: target tetrahedron edge length in mm (> 0); the mesh size parameter.
        backend: one of :data:`BACKENDS`.
        timeout_s: hard wall-clock limit for the mesher child process, in seconds (> 0).
        envelope_rel: fTetWild surface envelope (max distance of the tet surface from the input),
            relative to the bounding-box diagonal, in (0, 0.05].
        threads: mesher threads (>= 1).
        stop_energy: fTetWild AMIPS energy at which optimisation stops (> 3, lower = better tets).
        refinement: optional finer size in a ball (fTetWild background sizing field; other backends
            ignore it).
        seed: fTetWild's random seed (int >= 0), or None for its own seeding from ``std::random_device`` (a
            different mesh every run). A seeded mesh is reproducible (see :mod:`fem.mesher_seed`; needs a C
            compiler, else the mesh is unseeded and :attr:`TetMesh.seeded` is False). Other backends ignore it.
    """

    edge_length_mm: float = 2.0
    backend: str = "ftetwild"
    timeout_s: float = 120.0
    envelope_rel: float = 1e-3
    threads: int = 1
    stop_energy: float = 10.0
    refinement: LocalRefinement | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if not self.edge_length_mm > 0:
            raise ConfigError(f"MeshSettings.edge_length_mm = {self.edge_length_mm!r}; need > 0 mm")
        if self.backend not in BACKENDS:
            raise ConfigError(f"MeshSettings.backend = {self.backend!r}; choose one of {BACKENDS}")
        if not self.timeout_s > 0:
            raise ConfigError(f"MeshSettings.timeout_s = {self.timeout_s!r}; need > 0 s")
        if not 0 < self.envelope_rel <= 0.05:
            raise ConfigError(f"MeshSettings.envelope_rel = {self.envelope_rel!r}; need 0 < value <= 0.05")
        if int(self.threads) != self.threads or self.threads < 1:
            raise ConfigError(f"MeshSettings.threads = {self.threads!r}; need an integer >= 1")
        if not self.stop_energy > 3:
            raise ConfigError(f"MeshSettings.stop_energy = {self.stop_energy!r}; need > 3")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or not 0 <= self.seed < 2**63):
            raise ConfigError(f"MeshSettings.seed = {self.seed!r}; need None or an integer >= 0")


@dataclass(frozen=True, eq=False)
class TetMesh:
    """Linear tetrahedral mesh with positively oriented cells.

    Attributes:
        points_mm: (n_nodes, 3) float64.
        tets: (n_tets, 4) int64, every signed volume > 0.
        quality: (n_tets,) radius ratio 3 r_in / R_circ in (0, 1].
        settings: the settings that produced it.
        mesh_time_s: wall time of the mesher including the child process start.
        seeded: True when the mesher ran with ``settings.seed`` (the mesh is reproducible).
    """

    points_mm: np.ndarray
    tets: np.ndarray
    quality: np.ndarray
    settings: MeshSettings
    mesh_time_s: float
    seeded: bool = False

    @property
    def min_quality(self) -> float:
        """Smallest radius ratio of the mesh, in (0, 1]."""
        return float(self.quality.min())

    @property
    def volume_mm3(self) -> float:
        """Total tet volume, mm^3."""
        return float(signed_volumes(self.points_mm, self.tets).sum())


def enclosed_volume_mm3(vertices_mm: np.ndarray, faces: np.ndarray) -> float:
    """Volume (mm^3) enclosed by a closed, outward-oriented triangle surface (V,3) mm / (F,3) int."""
    v = np.asarray(vertices_mm, float)[np.asarray(faces)]
    return float(abs(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) / 6.0)


def estimated_tets(volume_mm3: float, settings: MeshSettings) -> float:
    """Tets a mesh of `settings` needs for `volume_mm3`: volume over the regular-tet volume h^3 / (6 sqrt 2),
    with the refinement ball (clipped to the body) at its finer size."""
    def per_mm3(h: float) -> float:
        """Regular tets of edge h (mm) per mm^3."""
        return 6.0 * np.sqrt(2.0) / h**3

    n = volume_mm3 * per_mm3(settings.edge_length_mm)
    r = settings.refinement
    if r is not None and r.edge_length_mm < settings.edge_length_mm:
        ball = min(4.0 / 3.0 * np.pi * r.radius_mm**3, volume_mm3)
        n += ball * (per_mm3(r.edge_length_mm) - per_mm3(settings.edge_length_mm))
    return float(n)


def check_mesh_size(vertices_mm: np.ndarray, faces: np.ndarray, settings: MeshSettings) -> None:
    """Raise :class:`SizeLimitError` before meshing if `settings` would exceed :data:`MAX_ESTIMATED_TETS`
    tets or :data:`MAX_SIZING_GRID_POINTS` sizing-grid points on this surface."""
    vertices_mm = np.asarray(vertices_mm, float)
    n = estimated_tets(enclosed_volume_mm3(vertices_mm, faces), settings)
    if n > MAX_ESTIMATED_TETS:
        raise SizeLimitError(
            f"edge length {settings.edge_length_mm:g} mm"
            + (f" ({settings.refinement.edge_length_mm:g} mm near the sensor)" if settings.refinement else "")
            + f" needs about {n:,.0f} tets, more than the limit of {MAX_ESTIMATED_TETS:,} "
            "(fem.tet_mesher.MAX_ESTIMATED_TETS, set by the memory of a direct solve); use a larger edge length")
    if settings.refinement is not None:
        span = vertices_mm.max(axis=0) - vertices_mm.min(axis=0)
        step = max(0.5 * settings.refinement.radius_mm, 1e-3)
        points = float(np.prod(np.ceil(1.1 * span / step) + 2))
        if points > MAX_SIZING_GRID_POINTS:
            raise SizeLimitError(
                f"refinement radius {settings.refinement.radius_mm:g} mm over a {span.max():g} mm body needs a "
                f"sizing grid of {points:,.0f} points, more than the limit of {MAX_SIZING_GRID_POINTS:,}; use a "
                "larger radius")


# ---------------------------------------------------------------- backends (run in the child)

def _load_ftetwild_extension():
    """Return pytetwild's compiled module.

    pytetwild 0.4.2's ``__init__`` imports its optional pyvista accessor unconditionally, so
    ``import pytetwild`` fails without pyvista (a large VTK dependency we do not otherwise need).
    The compiled extension itself has no such dependency; load it from the package directory.
    """
    try:
        return importlib.import_module("pytetwild.PyfTetWildWrapper")
    except ImportError:
        pass
    spec = importlib.util.find_spec("pytetwild")
    if spec is None or spec.origin is None:
        raise MesherError("backend 'ftetwild' needs the pytetwild package (pip install pytetwild)")
    so = sorted(Path(spec.origin).parent.glob("PyfTetWildWrapper*"))
    so = [p for p in so if p.suffix in (".so", ".pyd")]
    if not so:
        raise MesherError(f"pytetwild at {Path(spec.origin).parent} has no compiled PyfTetWildWrapper")
    ext_spec = importlib.util.spec_from_file_location("PyfTetWildWrapper", so[0])
    module = importlib.util.module_from_spec(ext_spec)
    ext_spec.loader.exec_module(module)
    return module


def _background_sizing(vertices: np.ndarray, s: MeshSettings):
    """Background tet grid over the bounding box carrying the target edge length at its nodes."""
    if s.refinement is None:
        return np.zeros((0, 3)), np.zeros((0, 4), dtype=np.int32), np.zeros(0)
    from skfem import MeshTet

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    pad = 0.05 * (hi - lo).max()
    r = s.refinement
    step = max(0.5 * r.radius_mm, 1e-3)
    axes = [np.linspace(lo[i] - pad, hi[i] + pad, int(np.ceil((hi[i] - lo[i] + 2 * pad) / step)) + 1)
            for i in range(3)]
    grid = MeshTet.init_tensor(*axes)
    pts = np.ascontiguousarray(grid.p.T, dtype=np.float64)
    d = np.linalg.norm(pts - np.asarray(r.center_mm, float), axis=1)
    w = np.clip((d - r.radius_mm) / r.radius_mm, 0.0, 1.0)
    vals = r.edge_length_mm + w * (s.edge_length_mm - r.edge_length_mm)
    return pts, np.ascontiguousarray(grid.t.T, dtype=np.int32), np.ascontiguousarray(vals, dtype=np.float64)


def _mesh_ftetwild(vertices: np.ndarray, faces: np.ndarray, s: MeshSettings):
    seeded = False
    if s.seed is not None:  # before the extension is loaded, so that it binds to the seeded device
        from .mesher_seed import seed_random_device

        seeded, _ = seed_random_device(s.seed, os.getcwd())
    ext = _load_ftetwild_extension()
    bg_v, bg_t, bg_val = _background_sizing(np.asarray(vertices, float), s)
    points, tets = ext.tetrahedralize_mesh(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.uint32),
        True,  # optimize
        False,  # skip_simplify
        0.05,  # edge_length_r (ignored when edge_length_abs > 0)
        float(s.edge_length_mm),
        float(s.envelope_rel),
        float(s.stop_energy),
        False,  # coarsen
        int(s.threads),
        80,  # num_opt_iter
        6,  # loglevel
        True,  # quiet
        False,  # vtk_ordering
        False,  # disable_filtering
        bg_v, bg_t, bg_val,
    )
    if seeded:
        from .mesher_seed import seed_calls

        seeded = seed_calls() > 0  # fTetWild really drew from the seeded device
    return points, tets, seeded


def _mesh_tetgen(vertices: np.ndarray, faces: np.ndarray, s: MeshSettings):  # optional, AGPL-3.0
    try:
        import tetgen
    except ImportError as exc:
        raise MesherError("backend 'tetgen' needs the optional AGPL-3.0 package: pip install tetgen") from exc
    tg = tetgen.TetGen(vertices, faces.astype(np.int32))
    # regular tet of edge h has volume h^3 / (6 sqrt 2)
    nodes, elems = tg.tetrahedralize(order=1, mindihedral=15, minratio=1.5,
                                     maxvolume=s.edge_length_mm**3 / (6 * np.sqrt(2)), quiet=True)[:2]
    return nodes, elems, False


def _mesh_gmsh(vertices: np.ndarray, faces: np.ndarray, s: MeshSettings):  # optional, GPL-2.0+
    try:
        import gmsh
    except ImportError as exc:
        raise MesherError("backend 'gmsh' needs the optional GPL package: pip install gmsh") from exc
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("body")
        tag = gmsh.model.addDiscreteEntity(2)
        node_tags = np.arange(1, len(vertices) + 1)
        gmsh.model.mesh.addNodes(2, tag, node_tags, np.asarray(vertices, dtype=float).ravel())
        gmsh.model.mesh.addElementsByType(tag, 2, [], (np.asarray(faces) + 1).ravel())
        loop = gmsh.model.geo.addSurfaceLoop([tag])
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", s.edge_length_mm)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.3 * s.edge_length_mm)
        gmsh.option.setNumber("General.NumThreads", int(s.threads))
        gmsh.model.mesh.generate(3)
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        _, elem = gmsh.model.mesh.getElementsByType(4)
        lookup = np.zeros(int(ntags.max()) + 1, dtype=np.int64)
        lookup[ntags.astype(np.int64)] = np.arange(len(ntags))
        return coords.reshape(-1, 3), lookup[elem.astype(np.int64)].reshape(-1, 4), False
    finally:
        gmsh.finalize()


_BACKEND_FUNCS = {"ftetwild": _mesh_ftetwild, "tetgen": _mesh_tetgen, "gmsh": _mesh_gmsh}


def _mesh_in_child(vertices: np.ndarray, faces: np.ndarray, settings: MeshSettings):
    """(points, tets, seeded) of one backend run."""
    return _BACKEND_FUNCS[settings.backend](vertices, faces, settings)


# ---------------------------------------------------------------- child-process runner

def _child_entry(conn, fn: Callable, args: tuple) -> None:
    # fTetWild writes a scratch file (__tracked_surface.stl) into the working directory: give the
    # child a private temporary one so nothing lands in the user's tree.
    scratch = tempfile.mkdtemp(prefix="fem_mesher_")
    os.chdir(scratch)
    try:
        conn.send(("started", os.getpid()))  # the parent's work deadline starts now, not at spawn
        result = fn(*args)
        conn.send(("ok", result))
    except BaseException as exc:  # report anything, including MesherError, to the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()
        shutil.rmtree(scratch, ignore_errors=True)


class _Child:
    """A spawned child computing ``fn(*args)`` with a wall-clock deadline.

    The deadline of `timeout_s` seconds starts when the child reports that it is running, so a slow interpreter
    start on a loaded machine is not counted against the work; the start itself has
    :data:`CHILD_START_TIMEOUT_S`.
    """

    def __init__(self, fn: Callable, args: tuple, timeout_s: float, what: str):
        ctx = mp.get_context("spawn")
        self.parent, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_child_entry, args=(child, fn, args), daemon=True)
        self.proc.start()
        child.close()
        self.deadline = time.monotonic() + CHILD_START_TIMEOUT_S
        self.started = False
        self.timeout_s, self.what = timeout_s, what

    def _message(self):
        """The child's next message, or None when the current deadline passed first."""
        proc, parent = self.proc, self.parent
        while True:
            remaining = self.deadline - time.monotonic()
            if remaining <= 0:
                return None
            if parent.poll(min(remaining, 0.2)):
                try:
                    return parent.recv()
                except EOFError:
                    return "error", "child closed the pipe without a result"
            if not proc.is_alive() and not parent.poll(0):
                raise MesherError(f"{self.what} child process died with exit code {proc.exitcode} "
                                  "before returning a mesh (native crash?)")

    def result(self):
        try:
            while True:
                msg = self._message()
                if msg is None:
                    if not self.started:
                        raise MesherError(f"{self.what} child process did not start within "
                                          f"{CHILD_START_TIMEOUT_S:g} s (machine overloaded?)")
                    raise MesherTimeoutError(
                        f"{self.what} did not finish within the hard limit of {self.timeout_s:g} s; the child "
                        f"process (pid {self.proc.pid}) was killed. Try a larger edge length, a different backend, "
                        "or a cleaner input surface.", pid=self.proc.pid)
                status, payload = msg
                if status != "started":
                    break
                self.started = True
                self.deadline = time.monotonic() + self.timeout_s
        finally:
            self.kill()
        if status != "ok":
            raise MesherError(f"{self.what} failed: {payload}")
        return payload

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()  # SIGKILL: cannot be ignored by a native loop
        self.proc.join(5)
        self.parent.close()


def run_in_child(fn: Callable, args: tuple, timeout_s: float, what: str = "mesher"):
    """Run ``fn(*args)`` in a spawned child; return its result or raise.

    ``fn`` must be importable by name (module-level). The child is SIGKILLed when ``timeout_s``
    elapses, so a hang in native code that ignores SIGTERM still ends.

    Raises:
        MesherTimeoutError: no result within ``timeout_s`` seconds.
        MesherError: the child raised (message forwarded) or died without a result.
    """
    return _Child(fn, args, timeout_s, what).result()


# ---------------------------------------------------------------- public entry point

def _clean(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
        raise MesherError(f"mesher returned no tetrahedra (cells shape {tets.shape})")
    used, inverse = np.unique(tets.ravel(), return_inverse=True)
    points, tets = points[used], inverse.reshape(-1, 4)
    vol = signed_volumes(points, tets)
    flip = vol < 0
    # a mesher uses one orientation convention; a mix of signs means inverted (tangled) cells, which
    # a patch test would not notice, so refuse them rather than flip them
    if 0 < flip.sum() < len(tets):
        raise MesherError(f"mesher returned a tangled mesh: {int(flip.sum())} of {len(tets)} tetrahedra are "
                          "inverted relative to the rest")
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]  # whole mesh left-handed -> right-handed
    return points, tets


def tetrahedralize(vertices_mm: np.ndarray, faces: np.ndarray, settings: MeshSettings | None = None) -> TetMesh:
    """Tetrahedralise a closed triangle surface.

    Args:
        vertices_mm: (n, 3) surface vertices in mm.
        faces: (m, 3) triangle vertex indices.
        settings: mesher choice, size and time limit.

    Raises:
        MesherTimeoutError, MesherError: see :func:`run_in_child`; also a degenerate or tangled mesh.
    """
    return tetrahedralize_many(vertices_mm, faces, [settings or MeshSettings()])[0]


def tetrahedralize_many(vertices_mm: np.ndarray, faces: np.ndarray, settings: list[MeshSettings]) -> list[TetMesh]:
    """Mesh one surface with several settings concurrently (one child process each).

    The meshers are single-threaded by default, so concurrent children use the machine's cores
    (a mesh-convergence study needs three sizes). Every child has its own hard time limit; on any
    error all remaining children are killed. Each size is checked against the limits
    (:func:`check_mesh_size`) before any child starts. Returns one :class:`TetMesh` per settings entry.
    """
    t0 = time.perf_counter()
    v, f = np.asarray(vertices_mm, float), np.asarray(faces)
    for s in settings:
        check_mesh_size(v, f, s)
    children = [_Child(_mesh_in_child, (v, f, s), s.timeout_s, f"tet mesher '{s.backend}'") for s in settings]
    out = []
    try:
        for s, child in zip(settings, children):
            points, tets, seeded = child.result()
            points, tets = _clean(points, tets)
            q = radius_ratio(points, tets)
            if q.min() <= 1e-8:
                raise MesherError(f"tet mesher '{s.backend}' produced a degenerate tetrahedron "
                                  f"(radius ratio {q.min():.3g})")
            out.append(TetMesh(points, tets, q, s, time.perf_counter() - t0, seeded=bool(seeded)))
    finally:
        for child in children:
            child.kill()
    return out
