"""`python -m tacmamba <command>`: the encoder's command line.

Each command lives in its own module, which registers it through ``add_parser(subparsers)``: ``info`` and
``demo`` (encoder_cli), ``data`` (data_cli), ``train`` (training_cli), ``eval`` (eval_cli), ``embed`` (embed_cli)
and ``bench-accuracy`` (accuracy_benchmark). Stage 2 has its own package and command line, ``python -m stage2``.
"""

from __future__ import annotations

import argparse
import sys

from tacbase.cli_runner import run
from tacbase.errors import EXIT_USAGE

from . import accuracy_benchmark, data_cli, embed_cli, encoder_cli, eval_cli, generalization_benchmark, training_cli
from .recorder import record_cli

COMMAND_MODULES = (encoder_cli, data_cli, training_cli, eval_cli, embed_cli, accuracy_benchmark, record_cli,
                   generalization_benchmark)


def cmd_stage2_moved(args) -> int:
    print("stage2-bench is now its own package's command: python -m stage2 bench ...", file=sys.stderr)
    return EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tacmamba", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    ps = sub.add_parser("stage2-bench", help="moved: run `python -m stage2 bench` instead", add_help=False,
                        prefix_chars="\0")
    ps.add_argument("ignored", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ps.set_defaults(func=cmd_stage2_moved)
    return p


def main(argv=None) -> int:
    return run(build_parser, argv)
