"""``python -m fem report [--cad DIR] --out DIR [--material NAME] [--edge-length-mm H] ...``,
``python -m fem sweep --grid GRID.toml --out DIR [--workers N] [--samples N] [--dask ADDRESS]`` and
``python -m fem materials``.

Exit codes: 0 ok; 2 usage; 3 bad input (CAD directory, contract version, ``--out``, a mesh beyond the size
limit) or a mesher/solver failure, as one ``error: ...`` line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tacbase.cli_runner import add_out, add_quiet, bounded_float, bounded_int, run

from .materials import PRESETS

# the finest edge a command line may ask for; the mesh-size limit (fem.tet_mesher.MAX_ESTIMATED_TETS) is the
# real bound and is checked against the body's volume before meshing
MIN_EDGE_MM = 0.05
MAX_EDGE_MM = 50.0


def _cmd_report(args: argparse.Namespace) -> int:
    from .load_study import StudyConfig
    from .report import run_report

    hs = args.sensor_edge_length_mm if args.sensor_edge_length_mm > 0 else None
    cfg = StudyConfig(material=args.material, edge_length_mm=args.edge_length_mm, sensor_edge_length_mm=hs,
                      max_load_N=args.max_load_n, n_steps=args.steps, report_contact=args.contact,
                      solver=args.solver)
    s = run_report(args.cad, Path(args.out), cfg, progress=not args.quiet)
    g = s["gain_kPa_per_N"][s["sensor_contact"]]
    print(f"wrote {args.out}: {s['mesh']['nodes']} nodes, {s['mesh']['elements']} tets, "
          f"gain fingertip {g['fingertip']:.2f} / fingerpad {g['fingerpad']:.2f} kPa/N ({s['sensor_contact']}), "
          f"total {s['timings_s']['report_total']:.1f} s")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .errors import ConfigError
    from .sweep.run import run_sweep

    if args.ray is not None:
        raise ConfigError("--ray: this toolkit's distributed engine is Dask distributed; use --dask ADDRESS "
                          "(or --dask local for a LocalCluster on this machine)")
    r = run_sweep(args.grid, args.out, workers=args.workers, samples=args.samples, seed=args.seed, dask=args.dask,
                  yes=args.yes, objective=args.objective, top=args.top, quiet=args.quiet)
    rows = r["rows"]
    counts = {s: sum(x["status"] == s for x in rows) for s in ("ok", "infeasible", "failed")}
    print(f"wrote {args.out}: {len(rows)} points ({counts['ok']} ok, {counts['infeasible']} infeasible, "
          f"{counts['failed']} failed; {r['ran']} solved now), {r['seconds']:.1f} s"
          + (f"; best {r['best'][0]['point_id']}" if r["best"] else "; no design meets every constraint"))
    return 0


def _add_sweep(sub) -> None:
    from .sweep.grid import MAX_POINTS
    from .sweep.summary import DEFAULT_OBJECTIVE

    sp = sub.add_parser("sweep", help="CAD x FEM over a parameter grid (TOML), resumable, local or on Dask")
    sp.add_argument("--grid", required=True, help="grid file: [cad.<section>] fields and [fem] options, each a "
                                                  "list of values or a {min, max} range (see examples/)")
    add_out(sp, what="sweep directory (new, empty, or an earlier `fem sweep` directory, which is resumed)",
            overwrite=False)
    sp.add_argument("--workers", type=bounded_int(1, 256, "--workers"), default=None,
                    help="local processes (or LocalCluster workers); default: the core count")
    sp.add_argument("--samples", type=bounded_int(1, MAX_POINTS, "--samples"), default=None,
                    help="Latin-hypercube draws over the ranges instead of the product of the lists")
    sp.add_argument("--seed", type=int, default=0, help="seed of the --samples draw")
    engine = sp.add_mutually_exclusive_group()
    engine.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler (tcp://host:8786) or "
                                                         "`local` (a LocalCluster here)")
    engine.add_argument("--ray", metavar="auto|ADDRESS", help=argparse.SUPPRESS)
    sp.add_argument("--yes", action="store_true", help="run a grid of more than 1000 points")
    sp.add_argument("--objective", default=DEFAULT_OBJECTIVE,
                    help="max:<column> or min:<column>; default max:min_gain (the smaller of the two gains)")
    sp.add_argument("--top", type=bounded_int(0, 100, "--top"), default=0,
                    help="write the CAD of the K best designs under DIR/top/")
    add_quiet(sp)
    sp.set_defaults(func=_cmd_sweep)


def _cmd_materials(args: argparse.Namespace) -> int:
    for m in PRESETS.values():
        print(f"{m.name:16s} E = {m.E_MPa:9.4g} MPa  nu = {m.nu:.3f}  -- {m.source}")
    return 0


def _add_report(sub) -> None:
    rp = sub.add_parser("report", help="run the fingertip load study with verification and write a report")
    rp.add_argument("--cad", type=Path, default=None,
                    help="output directory of `python -m fingertip_cad build` (default: build the default design)")
    add_out(rp, what="report directory, e.g. reports/fem (new, empty, or an earlier `fem report` output, which "
                     "is replaced whole)", overwrite=False)
    rp.add_argument("--material", default="tpu_95a", choices=sorted(PRESETS))
    rp.add_argument("--edge-length-mm", type=bounded_float(MIN_EDGE_MM, MAX_EDGE_MM, "--edge-length-mm"),
                    default=1.5, help="target tet edge length (mm)")
    rp.add_argument("--sensor-edge-length-mm", type=bounded_float(0.0, MAX_EDGE_MM, "--sensor-edge-length-mm"),
                    default=0.5, help="finer tet edge length around the sensor face (mm); 0 = uniform mesh")
    rp.add_argument("--contact", default="unilateral", choices=["unilateral", "bonded"],
                    help="sensor contact mode of the summary's `modes` block")
    rp.add_argument("--solver", default="auto", choices=["auto", "pardiso", "superlu"],
                    help="sparse direct solver (auto: MKL PARDISO via pypardiso if installed, else SuperLU)")
    rp.add_argument("--max-load-n", type=bounded_float(0.0, 1e4, "--max-load-n", lo_open=True), default=10.0,
                    help="largest applied load (N)")
    rp.add_argument("--steps", type=bounded_int(11, 1001, "--steps"), default=11,
                    help="load values from 0 to --max-load-n")
    add_quiet(rp, no_progress_alias=True)
    rp.set_defaults(func=_cmd_report)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m fem", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    _add_report(sub)
    _add_sweep(sub)
    sub.add_parser("materials", help="list material presets with sources").set_defaults(func=_cmd_materials)
    return ap


def main(argv: list[str] | None = None) -> int:
    return run(build_parser, argv)
