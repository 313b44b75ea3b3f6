"""``wastseg bench REC.mcap``: per-stage median milliseconds of the pipeline, total, frames/s.

Frames are decoded before timing starts and each runs once untimed (warm-up: imports, compiled
kernels); then every frame runs ``--repeats`` times with a cold stage cache (each run recomputes
every stage), and each stage's figure is the median over all runs.
A second table times a relabel-weight change with a warm stage cache, the live-tuning case.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from wastseg.belt import scene_indices
from wastseg.cache import StageCache
from wastseg.cli._common import (
    add_pipeline_options,
    add_recording_options,
    load_background,
    load_params,
    open_rec,
)
from wastseg.errors import WastsegError
from wastseg.pipeline import STAGE_NAMES
from wastseg.pipeline import run as run_pipeline


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="pipeline speed: per-stage median ms, total, frames/s",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("recording", metavar="REC.mcap")
    p.add_argument("--frames", type=int, default=20, metavar="N", help="frames to time (20)")
    p.add_argument("--repeats", type=int, default=3, metavar="R", help="runs per frame (3)")
    p.add_argument(
        "--kind", choices=("simple", "complex", "any"), default="any", help="scene kind to time"
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument(
        "--cores",
        type=int,
        default=1,
        metavar="N",
        help="pin the process to N cores and OpenCV to N threads (1: the one-core figure)",
    )
    add_pipeline_options(p)
    add_recording_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.frames < 1 or args.repeats < 1:
        raise WastsegError("--frames and --repeats must be >= 1")
    _pin(args.cores)
    params = load_params(args)
    with open_rec(args.recording, args) as rec:
        bg = load_background(rec, args, params)
        idx = scene_indices(rec, bg)
        if args.kind != "any":
            idx = [i for i in idx if rec.scene_kinds and rec.scene_kinds[i] == args.kind]
        frames = [rec[i] for i in idx[: args.frames]]
    if not frames:
        raise WastsegError(f"{args.recording}: no {args.kind} scene frames to time")
    p = bg.params
    per_stage: dict[str, list[float]] = {s: [] for s in (*STAGE_NAMES, "total")}
    for f in frames:  # warm-up, untimed: imports, loading compiled kernels (some run only
        run_pipeline(f, bg.model, p)  # on some frames), the allocator
    for _ in range(args.repeats):
        for f in frames:
            t = run_pipeline(f, bg.model, p).timings_ms
            for s in per_stage:
                per_stage[s].append(t.get(s, 0.0))
    # live tuning: a relabel weight moves, everything upstream comes from the cache
    tuning: list[float] = []
    reran: set[str] = set()
    for f in frames:
        cache = StageCache()
        run_pipeline(f, bg.model, p, cache)
        for k in range(args.repeats):
            q = p.replace("relabel.w_lab", round(p.relabel.w_lab * (0.9 - 0.05 * k), 3))
            t0 = time.perf_counter()
            r = run_pipeline(f, bg.model, q, cache)
            tuning.append((time.perf_counter() - t0) * 1000.0)
            reran.update(r.ran)
    med = {s: statistics.median(v) for s, v in per_stage.items()}
    report = {
        "recording": str(args.recording),
        "frames": len(frames),
        "repeats": args.repeats,
        "cores": args.cores,
        "median_ms": med,
        "fps": 1000.0 / med["total"] if med["total"] > 0 else float("inf"),
        "relabel_change_median_ms": statistics.median(tuning),
        "relabel_change_reran": sorted(reran, key=STAGE_NAMES.index),
    }
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(
        f"{report['frames']} frames x {args.repeats} runs on {args.cores} core(s), {args.recording}"
    )
    print(f"{'stage':<14}{'median ms':>10}")
    for s in STAGE_NAMES:
        print(f"{s:<14}{med[s]:>10.2f}")
    print(f"{'total':<14}{med['total']:>10.2f}   ({report['fps']:.1f} frames/s)")
    print(
        f"relabel weight change (warm cache): {report['relabel_change_median_ms']:.2f} ms, "
        f"re-ran {', '.join(report['relabel_change_reran'])}"
    )
    return 0


def _pin(cores: int) -> None:
    """Run on ``cores`` CPUs: the affinity mask (Linux) and OpenCV's thread pool."""
    if cores < 1:
        raise WastsegError(f"--cores must be >= 1, got {cores}")
    import cv2

    cv2.setNumThreads(cores)
    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, set(allowed[:cores]))
