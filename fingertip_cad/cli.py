"""``python -m fingertip_cad build [--config FILE] [--gripper NAME] [--sensor NAME] --out DIR`` and
``python -m fingertip_cad presets``.

Exit codes: 0 ok; 1 the build ran and a part check failed (the files are written, for inspection); 2 usage;
3 bad input (design file, preset name, ``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from tacbase.cli_runner import add_out, add_quiet, run


def _cmd_build(args: argparse.Namespace) -> int:
    from tacbase.atomic_output import staged_output_dir

    from . import presets
    from .assembly import build
    from .build_outputs import BUILD_COMMAND, write_build
    from .config_io import load_design, save_design
    from .params import FingertipDesign

    design = load_design(args.config) if args.config else FingertipDesign()
    if args.gripper:
        design = dataclasses.replace(design, gripper=presets.gripper(args.gripper))
    if args.sensor:
        design = dataclasses.replace(design, sensor=presets.sensor(args.sensor))
    # an earlier build in --out is derived data, so this same command may replace it; anything else is refused
    with staged_output_dir(args.out, BUILD_COMMAND, overwrite=True, inputs=[args.config]) as stage:
        b = build(design)
        files = write_build(b, stage, preview=not args.no_preview)
        save_design(design, stage / "design.toml")
    failed = [k for k, v in b.checks.items() if not v]
    if not args.quiet:
        for name in ("contact_body", "sensor_seat", "side_panel_left", "side_panel_right", "clamp_a", "clamp_b"):
            r = b.reports[name]
            print(f"{name:17s} {r.volume_mm3:9.1f} mm^3  watertight={r.watertight}  genus={r.genus}  "
                  f"min_wall={r.min_wall_mm:.3f} mm")
        for name, p in b.patches.items():
            print(f"patch {name:14s} {len(p.triangles):5d} tris  {p.area_mm2:8.2f} mm^2  normal="
                  f"({p.normal[0]:+.3f}, {p.normal[1]:+.3f}, {p.normal[2]:+.3f})")
    print(f"checks: {len(b.checks) - len(failed)}/{len(b.checks)} pass; build {b.timings_s['total']:.2f} s; "
          f"wrote {len(files) + 1} files to {args.out}")
    if failed:
        print("failed checks: " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0


def _cmd_presets(args: argparse.Namespace) -> int:
    from . import presets

    print("grippers (use --gripper NAME):")
    for name, g in presets.GRIPPERS.items():
        print(f"  {name:14s} jaw {g.jaw_width_mm:g} x {g.jaw_thickness_mm:g} mm, straight length "
              f"{g.jaw_length_mm:g} mm, stroke {g.stroke_mm:g} mm -- {g.description}")
        for k, src in g.sources.items():
            print(f"      {k}: {src}")
    print("sensors (use --sensor NAME):")
    for name, s in presets.SENSORS.items():
        print(f"  {name:14s} body D{s.body_diameter_mm:g} x {s.body_height_mm:g} mm, button "
              f"D{s.button_diameter_mm:g} x {s.button_height_mm:g} mm, cable D{s.cable_diameter_mm:g} mm, "
              f"{s.rated_force_n:g} N -- {s.description}")
        for k, src in s.sources.items():
            print(f"      {k}: {src}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m fingertip_cad", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    pb = sub.add_parser("build", help="build all parts, run the checks and write STL/3MF/JSON/PNG")
    pb.add_argument("--config", help="design file (.toml or .json); missing sections keep defaults")
    pb.add_argument("--gripper", help="gripper preset name (see `presets`); overrides the config's")
    pb.add_argument("--sensor", help="sensor preset name (see `presets`); overrides the config's")
    add_out(pb, what="output directory (new, empty, or an earlier `fingertip_cad build` output, which is "
                     "replaced whole)", overwrite=False)
    pb.add_argument("--no-preview", action="store_true", help="skip preview.png")
    add_quiet(pb)
    pb.set_defaults(func=_cmd_build)
    pp = sub.add_parser("presets", help="list gripper and sensor presets with their sources")
    pp.set_defaults(func=_cmd_presets)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run(build_parser, argv)
