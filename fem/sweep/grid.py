"""The sweep's grid file (TOML) and the points it defines.

Layout: CAD fields under ``[cad.<section>]`` by the design file's own section and field names, FEM options
under ``[fem]``. A list is the values to take, a scalar one value, a table ``{min = .., max = ..}`` a range
(only with ``--samples N``: Latin-hypercube draws; lists are then stratified-sampled too). Without
``--samples`` the points are the product of the lists. Result columns are ``<section>.<field>`` and
``fem.<option>``. Every problem is a :class:`GridError` naming the file, the key, the value and what was
expected, raised before any work starts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from fingertip_cad.params import SECTIONS

from ..errors import FemError
from ..materials import PRESETS

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

# FEM options a grid may sweep: name -> (kind, lower bound, upper bound); bounds are checked before any work
FEM_OPTIONS: dict[str, tuple[str, float | None, float | None]] = {
    "material": ("preset", None, None),
    "edge_length_mm": ("float", 0.5, 20.0),
    "sensor_edge_length_mm": ("float", 0.0, 20.0),  # 0 = uniform mesh
    "envelope_rel": ("float", 1e-4, 0.05),  # fTetWild envelope; default: the sweep's (fem.sweep.run.SETTINGS)
}
# the default sweep mesh: coarser than the report's 1.5 mm (0.5 mm at the sensor), see benchmarks/fem_sweep.py
DEFAULT_FEM = {"material": "tpu_95a", "edge_length_mm": 3.0, "sensor_edge_length_mm": 1.0}
MAX_POINTS = 100_000  # beyond this a grid is refused outright (the point list itself is held in memory)
CONFIRM_POINTS = 1_000  # beyond this a grid needs --yes
MAX_GRID_FILE_BYTES = 1 << 20


class GridError(FemError):
    """A malformed grid file or a grid too large to run; the message names file, key, value and expectation."""


@dataclass(frozen=True)
class Axis:
    """One swept parameter: column name ``section.field`` / ``fem.option``, its kind and values or range."""

    column: str
    kind: str  # "float", "int", "str", "preset"
    values: tuple | None = None  # a list axis
    lo: float | None = None  # a range axis (with --samples)
    hi: float | None = None


@dataclass(frozen=True)
class Grid:
    """A validated grid: its axes (CAD first, then FEM) and the file it came from."""

    axes: tuple[Axis, ...]
    source: str

    @property
    def has_ranges(self) -> bool:
        return any(a.values is None for a in self.axes)

    @property
    def columns(self) -> list[str]:
        return [a.column for a in self.axes]

    def n_points(self, samples: int | None) -> int:
        """Points the sweep will run: the product of the lists, or `samples`."""
        if samples:
            return samples
        self._refuse_ranges()
        return math.prod(len(a.values) for a in self.axes)

    def _refuse_ranges(self) -> None:
        ranged = [a.column for a in self.axes if a.values is None]
        if ranged:
            raise GridError(f"{self.source}: {ranged} are ranges {{min, max}}; ranges need --samples N "
                            "(or give a list of values)")

    def points(self, samples: int | None = None, seed: int = 0) -> list[dict]:
        """The points as ``{column: value}`` dicts, in a fixed order (product order, or the LHS draw order)."""
        if samples:
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise GridError(f"--seed {seed!r}: expected a non-negative integer (the Latin-hypercube seed)")
            return _latin_hypercube(self.axes, samples, seed)
        self._refuse_ranges()
        return [dict(zip(self.columns, combo)) for combo in itertools.product(*(a.values for a in self.axes))]


def _err(source: str, key: str, value, expected: str) -> GridError:
    return GridError(f"{source}: {key} = {value!r}: expected {expected}")


def _cad_kinds() -> dict[str, dict[str, str]]:
    """section -> field -> kind, from the design dataclasses (the design file's own names)."""
    out = {}
    for section, (klass, table) in SECTIONS.items():
        out[section] = {f.name: str(f.type) for f in dataclasses.fields(klass)
                        if str(f.type) in ("float", "int", "str")}
        if table is not None:
            out[section]["preset"] = "str"
    return out


def _check_scalar(source: str, key: str, v, kind: str, lo=None, hi=None):
    if kind in ("str", "preset"):
        if not isinstance(v, str):
            raise _err(source, key, v, "a string" if kind == "str" else f"one of {sorted(PRESETS)}")
        if kind == "preset" and v not in PRESETS:
            raise _err(source, key, v, f"one of {sorted(PRESETS)}")
        return v
    if isinstance(v, bool) or not isinstance(v, int | float) or (kind == "int" and not isinstance(v, int)):
        raise _err(source, key, v, "an integer" if kind == "int" else "a number (in the unit the name ends with)")
    if not math.isfinite(v):
        raise _err(source, key, v, "a finite number")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _err(source, key, v, f"a value in [{lo}, {hi}]")
    return v


def _axis(source: str, column: str, raw, kind: str, lo=None, hi=None) -> Axis:
    if isinstance(raw, dict):
        if set(raw) != {"min", "max"}:
            raise _err(source, column, raw, "a list of values or a range table {min = .., max = ..}")
        if kind in ("str", "preset"):
            raise _err(source, column, raw, "a list of values (a range needs a numeric field)")
        a, b = (_check_scalar(source, f"{column}.{k}", raw[k], kind, lo, hi) for k in ("min", "max"))
        if not a < b:
            raise _err(source, column, raw, "min < max")
        return Axis(column, kind, lo=float(a), hi=float(b))
    values = raw if isinstance(raw, list) else [raw]
    if not values:
        raise _err(source, column, raw, "at least one value")
    checked = tuple(_check_scalar(source, f"{column}[{i}]", v, kind, lo, hi) for i, v in enumerate(values))
    if len(set(checked)) != len(checked):
        raise _err(source, column, raw, "distinct values")
    return Axis(column, kind, values=checked)


def parse_grid(data: dict, source: str = "<grid>") -> Grid:
    """Validate a parsed grid table; see the module docstring for the layout."""
    if not isinstance(data, dict) or not data:
        raise GridError(f"{source}: the grid is empty; expected [cad.<section>] and/or [fem] tables")
    unknown = set(data) - {"cad", "fem"}
    if unknown:
        raise GridError(f"{source}: unknown table(s) {sorted(unknown)}; expected [cad.<section>] and [fem]")
    kinds = _cad_kinds()
    axes: list[Axis] = []
    cad = data.get("cad", {})
    if not isinstance(cad, dict):
        raise _err(source, "cad", cad, "tables [cad.<section>]")
    for section, fields in cad.items():
        if section not in kinds:
            raise GridError(f"{source}: unknown CAD section [cad.{section}]; allowed: {sorted(kinds)}")
        if not isinstance(fields, dict):
            raise _err(source, f"cad.{section}", fields, "a table of field = values")
        for name, raw in fields.items():
            if name not in kinds[section]:
                raise GridError(f"{source}: unknown parameter cad.{section}.{name}; allowed in [cad.{section}]: "
                                f"{sorted(kinds[section])}")
            axis = _axis(source, f"{section}.{name}", raw, kinds[section][name])
            table = SECTIONS[section][1]
            if name == "preset" and any(v not in table for v in axis.values or ()):
                raise _err(source, f"cad.{section}.preset", raw, f"preset names from {sorted(table)}")
            axes.append(axis)
    fem = data.get("fem", {})
    if not isinstance(fem, dict):
        raise _err(source, "fem", fem, "a table of option = values")
    for name, raw in fem.items():
        if name not in FEM_OPTIONS:
            raise GridError(f"{source}: unknown FEM option fem.{name}; allowed: {sorted(FEM_OPTIONS)}")
        kind, lo, hi = FEM_OPTIONS[name]
        axes.append(_axis(source, f"fem.{name}", raw, kind, lo, hi))
    if not axes:
        raise GridError(f"{source}: the grid names no parameter; expected [cad.<section>] and/or [fem] entries")
    return Grid(tuple(axes), source)


def load_grid(path: str | Path) -> Grid:
    """Read and validate a grid file (TOML); :class:`GridError` on any problem."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_GRID_FILE_BYTES:
            raise GridError(f"{path}: larger than {MAX_GRID_FILE_BYTES} bytes; not a grid file")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise GridError(f"{path}: cannot read the grid file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise GridError(f"{path}: not UTF-8 text (byte {exc.start}); expected TOML") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GridError(f"{path}: invalid TOML: {exc}") from None
    return parse_grid(data, str(path))


def check_size(grid: Grid, samples: int | None, yes: bool) -> int:
    """The number of points; :class:`GridError` beyond :data:`MAX_POINTS`, or beyond :data:`CONFIRM_POINTS`
    without `yes`."""
    n = grid.n_points(samples)
    if n > MAX_POINTS:
        raise GridError(f"{grid.source}: {n:,} points exceed the limit of {MAX_POINTS:,} points per sweep "
                        "(fem.sweep.grid.MAX_POINTS); split the grid or use --samples")
    if n > CONFIRM_POINTS and not yes:
        raise GridError(f"{grid.source}: {n:,} points (more than {CONFIRM_POINTS:,}); pass --yes to run them")
    return n


def _latin_hypercube(axes: tuple[Axis, ...], n: int, seed: int) -> list[dict]:
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=len(axes), seed=seed).random(n)
    points = []
    for row in u:
        p = {}
        for a, x in zip(axes, row):
            if a.values is not None:
                p[a.column] = a.values[min(int(x * len(a.values)), len(a.values) - 1)]
            elif a.kind == "int":
                p[a.column] = int(round(a.lo + x * (a.hi - a.lo)))
            else:
                p[a.column] = round(float(a.lo + x * (a.hi - a.lo)), 6)
        points.append(p)
    return points


def split_point(point: dict) -> tuple[dict, dict]:
    """A point's CAD overrides as a design-file dict ``{section: {field: value}}`` and its FEM options
    (defaults filled in from :data:`DEFAULT_FEM`)."""
    cad: dict[str, dict] = {}
    fem = dict(DEFAULT_FEM)
    for column, v in point.items():
        head, name = column.split(".", 1)
        if head == "fem":
            fem[name] = v
        else:
            cad.setdefault(head, {})[name] = v
    return cad, fem


def point_hash(point: dict, settings: dict) -> str:
    """12 hex digits identifying a point and the study settings it is solved with (the resume key)."""
    cad, fem = split_point(point)
    blob = json.dumps({"cad": cad, "fem": fem, "settings": settings}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def geometry_key(point: dict) -> str:
    """Points with the same key share one CAD build and one mesh: everything but the material."""
    cad, fem = split_point(point)
    fem = {k: v for k, v in fem.items() if k != "material"}
    return json.dumps({"cad": cad, "fem": fem}, sort_keys=True)


__all__ = ["Axis", "Grid", "GridError", "FEM_OPTIONS", "DEFAULT_FEM", "MAX_POINTS", "CONFIRM_POINTS", "load_grid",
           "parse_grid", "check_size", "split_point", "point_hash", "geometry_key"]
