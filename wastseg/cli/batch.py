"""``wastseg batch REC... --out DIR``: segment and evaluate many recordings, locally or on Dask."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from wastseg.batch import make_jobs, run_dask, run_local, summary
from wastseg.cli._common import Progress, add_recording_options, load_params
from wastseg.errors import WastsegError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "batch",
        help="segment and evaluate many recordings (process pool or Dask cluster)",
        description="Segment every recording into DIR/<name>/ (the dataset format) and, when it "
        "has ground truth, score it into DIR/<name>.eval.json; DIR/batch.json sums up. Runs on "
        "a local process pool, or on a Dask distributed cluster with --scheduler. Outputs that "
        "are already complete are skipped, so a rerun only does what is missing.",
    )
    p.add_argument("recordings", metavar="REC.mcap", nargs="+")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786)"
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local pool size (default: the CPU count; 1 runs in this process)",
    )
    p.add_argument(
        "--background",
        metavar="BG",
        help="empty-belt recording (.mcap), a saved model (.npz) or 'plane' for every "
        "recording; default: each recording's own belt-only frames",
    )
    p.add_argument("--params", metavar="P.toml", help="parameter preset (TOML)")
    p.add_argument(
        "--preset", choices=("default", "paper"), help="named preset (instead of --params)"
    )
    add_recording_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.scheduler and args.workers is not None:
        raise WastsegError("--workers is for the local pool; a Dask cluster has its own")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise WastsegError(f"--workers must be >= 1, got {workers}")
    params = load_params(args)
    topics = {
        "color": args.color_topic,
        "depth": args.depth_topic,
        "calibration": args.calibration_topic,
    }
    out = Path(args.out)
    jobs = make_jobs(args.recordings, out, params, background=args.background, topics=topics)
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress("batch", len(jobs))
    t0 = time.perf_counter()
    runner = run_dask(jobs, args.scheduler) if args.scheduler else run_local(jobs, workers)
    outcomes = []
    for o in runner:
        outcomes.append(o)
        progress.step()
        did = "segmented" if o.segmented else "already done"
        score = ""
        if o.scores:
            lo, hi = o.scores["paper_clipped_ci"]
            score = f", P clipped {o.scores['paper_clipped']:.3f}"
            if lo is not None and hi is not None:
                score += f" [{lo:.3f}, {hi:.3f}]"
        sys.stdout.write(f"{o.name}: {o.n_frames} frames, {o.n_objects} objects ({did}{score})\n")
        sys.stdout.flush()
    doc = summary(outcomes)
    doc["seconds"] = time.perf_counter() - t0
    tmp = out / ".batch.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    tmp.replace(out / "batch.json")
    done = sum(o.segmented for o in outcomes)
    print(
        f"{out}: {len(outcomes)} recordings ({done} segmented, {len(outcomes) - done} already "
        f"done) in {doc['seconds']:.1f} s"
    )
    return 0
