"""``python -m tacmamba data check FILE`` and ``data generate``.

``check`` validates a recording (the one validation layer, :mod:`tactile_data.recordings`) and prints its
summary, or validates every recording of a folder (a dataset, :mod:`tactile_data.recording_folder`) and prints one
table, exiting 3 and naming each bad file when any is refused; ``summary DIR --plot FILE.png`` adds a figure of the
force traces with their detected phase boundaries; ``generate`` writes a synthetic episode as a
recording (NPZ with ``label_*`` arrays, or CSV), or with ``--episodes N`` a recording folder of N episodes
(``episode_<6 digits>.npz|csv``, the first ``--labelled M`` of them with their ``label_*`` arrays, the rest force
only), written whole with a manifest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacbase.atomic_output import refuse_output_onto_inputs, staged_output_dir
from tacbase.cli_runner import add_quiet, bounded_int, one_line
from tacbase.markdown_table import markdown_table
from tactile_data.errors import TactileDataError
from tactile_data.recording_folder import FOLDER_TABLE_HEADERS, folder_table_rows, load_folder
from tactile_data.recordings import from_arrays, load_recording, save_recording
from tactile_data.task_generators import BUTTON_PRESSES, MAX_EPISODE_TICKS, TASKS, GeneratorConfig, generate_episode

from .eval_cli import add_recording_policies

GENERATE_COMMAND = "tacmamba data generate"
MAX_GENERATED_EPISODES = 10_000
MAX_GENERATED_TICKS = 100_000_000   # one generated folder: 278 h of the 100 Hz stream (~1.2 GB as NPZ)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("data", help="validate recordings / generate synthetic tactile episodes")
    sub = p.add_subparsers(dest="data_cmd", required=True)
    c = sub.add_parser("check", help="validate a CSV/NPZ recording (or a folder of them) and print a summary")
    c.add_argument("file", help="a .csv / .npz recording, or a folder of them")
    add_recording_policies(c)
    add_quiet(c)
    c.set_defaults(func=cmd_check)
    m = sub.add_parser("summary", help="validate a folder of recordings, print its table and plot the traces")
    m.add_argument("folder", help="a folder of .csv / .npz recordings")
    m.add_argument("--plot", required=True, metavar="FILE.png",
                   help="force traces with the detected phase boundaries")
    add_recording_policies(m)
    add_quiet(m)
    m.set_defaults(func=cmd_summary)
    g = sub.add_parser("generate", help="write a synthetic episode as a recording, or a folder of them (--episodes)")
    g.add_argument("--task", choices=TASKS, default="button")
    g.add_argument("--ticks", type=bounded_int(500, MAX_EPISODE_TICKS, "--ticks"), default=5000,
                   help="episode length in 100 Hz ticks")
    g.add_argument("--seed", type=bounded_int(0, 2**32 - 1, "--seed"), default=0)
    g.add_argument("--out", required=True, help=".npz or .csv; with --episodes a directory")
    g.add_argument("--episodes", type=bounded_int(1, MAX_GENERATED_EPISODES, "--episodes"), default=None,
                   help="write a recording folder of this many episodes into --out")
    g.add_argument("--labelled", type=bounded_int(0, MAX_GENERATED_EPISODES, "--labelled"), default=None,
                   help="with --episodes: how many of them carry their labels (default: all); the rest are "
                        "written without label_* columns, as unlabelled recordings")
    g.add_argument("--presses", choices=BUTTON_PRESSES, default="diverse",
                   help="button press process: diverse (default; what `train --task button` trains on) or narrow "
                        "(the earlier generator: tactile presses at 15-35 mm/s, one sensor)")
    g.add_argument("--format", choices=("npz", "csv"), default="npz", help="with --episodes: the files' format")
    g.add_argument("--overwrite", action="store_true", help="with --episodes: replace an earlier generated folder")
    add_quiet(g)
    g.set_defaults(func=cmd_generate)


def cmd_check(args) -> int:
    if Path(args.file).is_dir():
        check_folder(args, args.file)
        return 0
    rec = load_recording(args.file, nan_policy=args.nan_policy, timing_policy=args.timing_policy)
    s = rec.summary()
    print(f"file: {s['file']}")
    print(f"samples: {s['samples']}  duration: {s['duration_s']:.3f} s")
    dec = "none" if s["declared_rate_hz"] is None else f"{s['declared_rate_hz']:.4g} Hz"
    print(f"rate: declared {dec}, measured {s['measured_rate_hz']:.4g} Hz")
    lo, hi = s["force_min_N"], s["force_max_N"]
    print(f"channels: {s['channels']}  force range: [{lo:.4g}, {hi:.4g}] N")
    print(f"masked samples: {s['masked_samples']}  gaps: {s['gaps']}  labels: {', '.join(s['labels']) or '-'}")
    print("ok")
    return 0


def cmd_summary(args) -> int:
    from tactile_data.recording_folder import recording_files

    from .data_summary_plot import plot_recordings
    refuse_output_onto_inputs([args.plot], recording_files(args.folder))
    entries = check_folder(args, args.folder)
    n = plot_recordings([e.recording for e in entries], Path(args.plot))
    print(f"wrote {args.plot} ({n} of {len(entries)} recordings drawn)")
    return 0


def check_folder(args, folder) -> list:
    """Validate every recording of `folder` and print the table; raises naming every refused file."""
    entries = load_folder(folder, nan_policy=args.nan_policy, timing_policy=args.timing_policy)
    print(markdown_table(FOLDER_TABLE_HEADERS, folder_table_rows(entries), ["l", "l"] + ["r"] * 8), end="")
    bad = [e for e in entries if e.error is not None]
    for e in bad:
        print(f"bad: {one_line(e.error)}")
    if bad:
        raise TactileDataError(f"{folder}: {len(bad)} of {len(entries)} recordings refused: "
                               + ", ".join(e.path.name for e in bad))
    labelled = sum("label_count" in e.recording.labels for e in entries)
    print(f"ok: {len(entries)} recordings, {labelled} labelled")
    return entries


def _generator_config(args) -> GeneratorConfig:
    return GeneratorConfig(task=args.task, length_ticks=args.ticks, button_presses=args.presses)


def cmd_generate(args) -> int:
    if args.episodes is not None:
        return generate_folder(args)
    if args.labelled is not None:
        raise TactileDataError("--labelled says how many of --episodes N carry labels: it needs --episodes")
    refuse_output_onto_inputs([args.out], [])
    ep = generate_episode(_generator_config(args), np.random.default_rng(args.seed))
    save_recording(args.out, from_arrays(ep.force_N, ep.labels))
    n_ev = int(ep.labels["label_count"][-1])
    print(f"wrote {args.out}: task={args.task} ticks={args.ticks} events={n_ev}")
    return 0


def generate_folder(args) -> int:
    """--episodes N: episode k (generator seed [seed, k]) as ``episode_<k:06d>.<format>``; the first --labelled of
    them keep their labels. The folder is staged and moved into place whole (an earlier one needs --overwrite)."""
    n_lab = args.episodes if args.labelled is None else args.labelled
    if n_lab > args.episodes:
        raise TactileDataError(f"--labelled {n_lab}: more than the --episodes {args.episodes} generated")
    gcfg = _generator_config(args)
    total = args.episodes * args.ticks
    if total > MAX_GENERATED_TICKS:
        raise TactileDataError(f"--episodes {args.episodes} x --ticks {args.ticks} = {total} ticks: more than the "
                               f"limit of {MAX_GENERATED_TICKS} ticks for one generated folder")
    from tacbase.progress import progress

    events = 0
    with staged_output_dir(args.out, GENERATE_COMMAND, overwrite=args.overwrite,
                           manifest_extra={"task": args.task, "ticks": args.ticks, "seed": args.seed,
                                           "episodes": args.episodes, "labelled": n_lab,
                                           "presses": gcfg.button_presses}) as stage:
        for k in progress(range(args.episodes), desc="episodes", quiet=args.quiet):
            ep = generate_episode(gcfg, np.random.default_rng([args.seed, k]))
            labels = ep.labels if k < n_lab else {}
            events += int(ep.labels["label_count"][-1])
            save_recording(stage / f"episode_{k:06d}.{args.format}", from_arrays(ep.force_N, labels))
    print(f"wrote {args.out}: {args.episodes} episodes of {args.ticks} ticks ({n_lab} labelled, "
          f"{args.episodes - n_lab} unlabelled), task={args.task} presses={args.presses} seed={args.seed}, "
          f"{events} events in all")
    return 0
