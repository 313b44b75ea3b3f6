"""``wastseg tune REC.mcap --trials N``: Optuna search of the Params ranges against ground truth."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wastseg.belt import scene_indices
from wastseg.cli._common import (
    add_recording_options,
    load_background,
    open_rec,
)
from wastseg.cli.eval import _ground_truth_source
from wastseg.errors import WastsegError
from wastseg.params import Params
from wastseg.tune import DEFAULT_SPACE, FIXED_KEYS, parse_space, tune, write_outputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="search parameters against ground truth (Optuna)",
        description="Search the Params ranges with Optuna's seeded TPE sampler, maximising the "
        "mean clipped paper P over REC's labeled frames. Writes best.toml, importances.json, "
        "trials.csv and trials.json into --out. Processes that share --storage and --study "
        "add trials to one study.",
    )
    p.add_argument("recording", metavar="REC.mcap")
    p.add_argument("--gt", metavar="DIR", help="ground-truth dataset (default: the recording's)")
    p.add_argument("--trials", type=int, required=True, metavar="N", help="trials to run here")
    p.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna storage: RDB URL (sqlite:///x.db, postgresql://...) or a journal file "
        "(*.log); default: sqlite:///OUT/study.db",
    )
    p.add_argument("--study", default="wastseg", metavar="NAME", help="study name")
    p.add_argument("--out", default="tune", metavar="DIR", help="output folder (default: tune)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (one per worker)")
    p.add_argument("--params", metavar="START.toml", help="start preset (default: defaults)")
    p.add_argument(
        "--space",
        metavar="KEY,...",
        help="comma-separated stage.field keys to search (default: "
        + ",".join(DEFAULT_SPACE).replace("%", "%%")
        + "); background keys are searchable but for those the belt model is fitted with ("
        + ", ".join(sorted(FIXED_KEYS))
        + ")",
    )
    p.add_argument("--frames", type=int, metavar="N", help="tune on at most N labeled frames")
    p.add_argument(
        "--background",
        metavar="BG",
        help="empty-belt recording (.mcap), a saved model (.npz) or 'plane'",
    )
    add_recording_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise WastsegError(f"--trials must be >= 1, got {args.trials}")
    start = Params.load(args.params) if args.params else Params.preset("default")
    space = parse_space(args.space)  # a wrong key is told before any frame is read
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    storage = args.storage or f"sqlite:///{(out / 'study.db').resolve()}"
    with open_rec(args.recording, args) as rec:
        bg = load_background(rec, args, start)
        gt_of = _ground_truth_source(rec, args)
        items = []
        for i in scene_indices(rec, bg):
            gt = gt_of(i)
            if gt is not None and gt.scene_kind != "belt":
                items.append((rec[i], gt))
            if args.frames is not None and len(items) >= args.frames:
                break
    if not items:
        raise WastsegError(f"{args.recording}: no scene frames with ground truth to tune on")
    print(f"tuning on {len(items)} labeled frames, study {args.study!r} in {storage}", flush=True)

    def progress(trial, best: float) -> None:  # noqa: ANN001
        changed = {k: v for k, v in trial.params.items() if v != bg.params.get(k)}
        shown = ", ".join(f"{k}={_short(v)}" for k, v in changed.items()) or "start params"
        sys.stdout.write(
            f"trial {trial.number:3d}: P clipped {trial.value:.4f}  best {best:.4f}  ({shown})\n"
        )
        sys.stdout.flush()

    res = tune(
        items,
        bg.model,
        bg.params,
        trials=args.trials,
        space=space,
        storage=storage,
        study_name=args.study,
        seed=args.seed,
        callback=progress,
    )
    paths = write_outputs(res, out)
    print(
        f"best P clipped {res.best_value:.4f} (start {res.start_value:.4f}) after "
        f"{res.n_trials} trials; wrote {', '.join(str(p) for p in paths.values())}"
    )
    return 0


def _short(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)
