"""``python -m fem report [--cad DIR] --out DIR [--material NAME] [--edge-length-mm H] ...`` and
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
    sub.add_parser("materials", help="list material presets with sources").set_defaults(func=_cmd_materials)
    return ap


def main(argv: list[str] | None = None) -> int:
    return run(build_parser, argv)
