"""The monitor page over a long run in headless Chromium: push rate, redraw rate, JS heap, DOM size, server RSS.

Usage: python benchmarks/monitor_soak.py [--seconds 120] [--recording REC.npz] [--checkpoint CK]
                                         [--out reports/monitor_soak.json] [--screenshot reports/monitor.png]
Replays a recording (default: a generated 60 s button episode, looped) through the monitor, keeps the page open and
samples every --sample-s seconds (the JS heap right after a forced garbage collection). The page must stay bounded:
exit 1 if the DOM node count changed, the live heap of the last quarter exceeds the first quarter's by more than
--heap-growth-mb, or the page received fewer than 20 updates/s.
Needs Debian's chromium and Playwright for Python (pip install -e .[browser-test]).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json  # noqa: E402
from tacbase.errors import require_module  # noqa: E402
from tactile_data.recordings import from_arrays, save_recording  # noqa: E402
from tactile_data.task_generators import GeneratorConfig, generate_batch  # noqa: E402
from vla_adapter.monitor.cli_command import add_parser, build_monitor  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
GENERATED_SEED = 11
PAGE_SAMPLE_JS = """() => ({updates: window.monitor.updates, draws: window.monitor.draws, seq: window.monitor.seq,
                              dom_nodes: document.getElementsByTagName('*').length})"""


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _monitor_args(recording: Path, checkpoint: str | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    add_parser(ap.add_subparsers(dest="command", required=True))
    argv = ["monitor", "--replay", str(recording), "--http-port", "0", "--out", tempfile.mkdtemp()]
    return ap.parse_args(argv + (["--checkpoint", checkpoint] if checkpoint else []))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="length of the soak [s]")
    ap.add_argument("--sample-s", type=float, default=5.0, help="sampling interval [s]")
    ap.add_argument("--recording", type=Path, default=None, help="recording to replay (default: generated)")
    ap.add_argument("--checkpoint", default=None, help="TacMamba checkpoint (a trained one shows the count)")
    ap.add_argument("--heap-growth-mb", type=float, default=2.0,
                    help="allowed growth of the live JS heap, first to last quarter [MB] (default 2)")
    ap.add_argument("--out", type=Path, default=Path("reports/monitor_soak.json"))
    ap.add_argument("--screenshot", type=Path, default=None, help="also save a screenshot of the page here")
    ap.add_argument("--screenshot-at-s", type=float, default=27.5,
                    help="stream time of the screenshot [s] (default 27.5: the generated episode's window then "
                         "holds a few presses)")
    args = ap.parse_args()
    if not 10 <= args.seconds <= 7200 or not 1 <= args.sample_s <= args.seconds / 2:
        print("error: need 10 <= --seconds <= 7200 and 1 <= --sample-s <= seconds / 2", file=sys.stderr)
        return 2
    sync_api = require_module("playwright.sync_api", "pip install -e .[browser-test] (and apt-get install chromium)")
    recording, what = args.recording, str(args.recording)
    if recording is None:
        what = f"generated button episode (seed {GENERATED_SEED}, 60 s, 10-12 presses per 50 s), looped"
        # dense presses, so that any 10 s window shows some
        cfg = GeneratorConfig(task="button", length_ticks=6000, attempts_per_5000=(10, 12))
        force, labels = generate_batch(cfg, 1, GENERATED_SEED)
        recording = Path(tempfile.mkdtemp()) / "button.npz"
        save_recording(recording, from_arrays(force[0], {"label_count": labels["label_count"][0]}))
    state, source, server = build_monitor(_monitor_args(recording, args.checkpoint))
    server.start()
    source.start()
    samples = []
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 960})
            page.goto(server.url)
            page.wait_for_function("window.monitor.updates > 0")
            cdp = page.context.new_cdp_session(page)
            if args.screenshot:
                ticks = int(round(args.screenshot_at_s * state.config.rate_hz))
                page.wait_for_function(f"window.monitor.seq >= {ticks} && window.monitor.draws > 0",
                                       timeout=(args.screenshot_at_s + 60) * 1000)
                args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.screenshot), full_page=True)
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) <= args.seconds:
                s = page.evaluate(PAGE_SAMPLE_JS)
                # the live heap right after a full collection (Chrome DevTools protocol): what the page keeps,
                # not the garbage of the last pushes
                cdp.send("HeapProfiler.collectGarbage")
                s["js_heap_mb"] = round(cdp.send("Runtime.getHeapUsage")["usedSize"] / 1048576, 3)
                s.update(t_s=round(t, 2), server_rss_mb=round(_rss_mb(), 1),
                         frames_per_s=state.status()["frames_per_s"])
                samples.append(s)
                time.sleep(args.sample_s)
            browser.close()
    finally:
        source.stop()
        server.stop()
    t = np.array([s["t_s"] for s in samples])
    upd = np.array([s["updates"] for s in samples])
    draws = np.array([s["draws"] for s in samples])
    heap = np.array([s["js_heap_mb"] for s in samples])
    q = max(1, len(samples) // 4)
    result = {
        "seconds": float(t[-1]),
        "updates_per_s": float((upd[-1] - upd[0]) / (t[-1] - t[0])),
        "draws_per_s": float((draws[-1] - draws[0]) / (t[-1] - t[0])),
        "dom_nodes": sorted({s["dom_nodes"] for s in samples}),
        "js_heap_mb_first_quarter": float(np.mean(heap[:q])),
        "js_heap_mb_last_quarter": float(np.mean(heap[-q:])),
        "server_rss_mb_first": samples[0]["server_rss_mb"],
        "server_rss_mb_last": samples[-1]["server_rss_mb"],
        "recording": what,
        "checkpoint": args.checkpoint,
        "samples": samples,
    }
    atomic_write_json(args.out, result)
    ok = (len(result["dom_nodes"]) == 1 and result["updates_per_s"] >= 20
          and result["js_heap_mb_last_quarter"] - result["js_heap_mb_first_quarter"] <= args.heap_growth_mb)
    print(f"monitor soak {result['seconds']:.0f} s: {result['updates_per_s']:.1f} updates/s, "
          f"{result['draws_per_s']:.1f} redraws/s, DOM nodes {result['dom_nodes']}, JS heap "
          f"{result['js_heap_mb_first_quarter']:.2f} -> {result['js_heap_mb_last_quarter']:.2f} MB, server RSS "
          f"{result['server_rss_mb_first']} -> {result['server_rss_mb_last']} MB -> {args.out}"
          + ("" if ok else "  FAILED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
