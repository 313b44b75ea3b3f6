"""``wastseg eval``: Table-1-style scores of the pipeline (and baselines) against ground truth."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from wastseg.baselines import BASELINES
from wastseg.belt import scene_indices
from wastseg.cli._common import (
    Background,
    Progress,
    add_pipeline_options,
    add_recording_options,
    load_background,
    load_params,
    open_rec,
    out_path,
)
from wastseg.errors import WastsegError
from wastseg.evaluate import Evaluation, evaluate
from wastseg.io import Recording
from wastseg.io.dataset import read_dataset
from wastseg.metrics import bootstrap_delta_ci, parse_size_bounds
from wastseg.params import Params
from wastseg.pipeline import PipelineResult
from wastseg.pipeline import run as run_pipeline
from wastseg.types import Frame, GroundTruth, Intrinsics


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="score segmentation against ground truth (Table 1 of the paper)",
        description="Score the pipeline (your params and the paper preset) and optionally the "
        "baselines on REC's ground truth, or compare two datasets with --pred DIR --gt DIR. "
        "Prints a table of methods x scene kinds (paper P raw and clipped, overlap F, "
        "boundary F, %75).",
    )
    p.add_argument("recording", metavar="REC.mcap", nargs="?")
    p.add_argument("--gt", metavar="DIR", help="ground-truth dataset (default: the recording's)")
    p.add_argument("--pred", metavar="DIR", help="predicted dataset to score against --gt")
    p.add_argument("--baselines", action="store_true", help="also score the baselines")
    p.add_argument("--no-paper", action="store_true", help="leave out the paper preset's row")
    p.add_argument("--json", metavar="OUT.json", help="write every score as JSON")
    p.add_argument("--chart", metavar="OUT.png", help="write a bar chart of the clipped P")
    p.add_argument("--frames", type=int, metavar="N", help="score at most N frames")
    p.add_argument(
        "--worst",
        type=int,
        default=0,
        metavar="N",
        help="also list the N objects with the lowest paper P_i (the raw mean's cost), with "
        "their frame and log time, for each pipeline row",
    )
    p.add_argument(
        "--by-size",
        nargs="?",
        const="coco",
        metavar="BOUNDS",
        help="also break the per-object scores down by object size: COCO's areas (small < "
        "32², medium < 96² px; the default) or increasing pixel bounds like 300,1000,3000",
    )
    p.add_argument(
        "--valid-only",
        action="store_true",
        help="score only pixels with valid depth (ground truth undefined there, e.g. mOSD)",
    )
    p.add_argument(
        "--compare",
        nargs=2,
        metavar=("A.toml", "B.toml"),
        help="regression gate: score presets A and B on REC, print per-frame deltas (B - A), "
        "exit 1 when B's mean clipped P or overlap F is below A's by more than --tolerance",
    )
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.01,
        metavar="T",
        help="--compare: allowed drop of the mean clipped P and overlap F (default 0.01)",
    )
    add_pipeline_options(p)
    add_recording_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.worst < 0:
        raise WastsegError(f"--worst must be >= 0, got {args.worst}")
    if args.by_size is not None and args.recording is None and args.by_size.endswith(".mcap"):
        # ``--by-size REC.mcap``: argparse gave the recording to the optional bounds
        args.recording, args.by_size = args.by_size, "coco"
    if args.by_size is not None:
        try:
            args.size_bounds = parse_size_bounds(args.by_size)
        except ValueError as exc:
            raise WastsegError(f"--by-size: {exc}") from None
    if args.compare:
        return _run_compare(args)
    if args.pred:
        if not args.gt or args.recording:
            raise WastsegError("--pred DIR needs --gt DIR and no recording")
        ev = _compare_datasets(Path(args.pred), Path(args.gt))
    elif not args.recording:
        raise WastsegError("give a recording (REC.mcap), or --pred DIR --gt DIR")
    else:
        with open_rec(args.recording, args) as rec:
            ev = _evaluate_recording(rec, args)
    _report(ev, args)
    return 0


def _evaluate_recording(rec: Recording, args: argparse.Namespace) -> Evaluation:
    params = load_params(args)
    bg = load_background(rec, args, params)
    gt_of = _ground_truth_source(rec, args)
    indices = [i for i in scene_indices(rec, bg) if gt_of(i) is not None]
    if args.frames is not None:
        indices = indices[: max(args.frames, 0)]
    if not indices:
        raise WastsegError(f"{rec.path}: no scene frames with ground truth to score")
    presets: dict[str, Params] = {"wastseg": bg.params}
    if not args.no_paper:
        paper = Params.preset("paper")
        if bg.params.background.mode == "plane":
            paper = paper.replace("background.mode", "plane")
        presets["paper"] = paper
    last: dict[str, PipelineResult] = {}

    def pipeline(name: str, p: Params):
        def predict(frame: Frame) -> np.ndarray:
            last[name] = run_pipeline(frame, bg.model, p)
            return last[name].labels

        return predict

    predictors = {name: pipeline(name, p) for name, p in presets.items()}
    if args.baselines:
        # baselines run on the product pipeline's foreground, computed just before
        for name, fn in BASELINES.items():
            predictors[name] = _on_foreground(fn, last)
    progress = Progress("eval", len(indices))

    def items() -> Iterator[tuple[int, Frame, GroundTruth]]:
        for i in indices:
            yield i, rec[i], gt_of(i)

    return evaluate(
        items(), predictors, valid_only=args.valid_only, progress=lambda _: progress.step()
    )


def _on_foreground(fn, last: dict[str, PipelineResult]):
    def predict(frame: Frame) -> np.ndarray:
        layers = last["wastseg"].layers
        fg = SimpleNamespace(
            mask=layers["foreground"], height_mm=layers["height"], local_masks=layers["local_masks"]
        )
        return fn(frame, fg)

    return predict


def _ground_truth_source(rec: Recording, args: argparse.Namespace):
    if args.gt:
        ds = read_dataset(args.gt)
        by_time = {f.log_time_ns: f for f in ds.frames}

        def from_dataset(i: int) -> GroundTruth | None:
            f = by_time.get(int(rec.timestamps_ns[i]))
            return None if f is None or f.review_status == "rejected" else f.to_ground_truth()

        return from_dataset
    if not rec.has_ground_truth:
        raise WastsegError(f"{rec.path}: no ground-truth topics; pass --gt DATASET")
    return rec.ground_truth


def _compare_datasets(pred_dir: Path, gt_dir: Path) -> Evaluation:
    pred, gt = read_dataset(pred_dir), read_dataset(gt_dir)
    by_time = {f.log_time_ns: f for f in pred.frames}
    pairs = [(g, by_time.get(g.log_time_ns)) for g in gt.frames if g.review_status != "rejected"]
    missing = [g.log_time_ns for g, p in pairs if p is None]
    if missing:
        raise WastsegError(
            f"{pred_dir}: {len(missing)} ground-truth frames have no prediction "
            f"(first log_time_ns {missing[0]})"
        )
    preds = {g.index: p.labels for g, p in pairs}

    def items() -> Iterator[tuple[int, Frame, GroundTruth]]:
        for g, _ in pairs:
            labels = g.to_ground_truth()
            h, w = labels.labels.shape
            k = Intrinsics.default_for(w, h)
            blank = Frame(
                np.zeros((h, w, 3), np.uint8),
                np.zeros((h, w), np.float32),
                k,
                g.log_time_ns,
                str(g.index),
            )
            yield g.index, blank, labels

    return evaluate(items(), {pred_dir.name: lambda f: preds[int(f.key)]})


def _report(ev: Evaluation, args: argparse.Namespace) -> None:
    sys.stdout.write(ev.to_markdown())
    bounds = getattr(args, "size_bounds", None)
    sizes = ev.by_size(bounds) if bounds is not None else None  # bootstrapped once, for both
    if sizes is not None:
        sys.stdout.write("\n" + ev.by_size_markdown(bounds, sizes))
    if args.worst:
        for method in (m for m in ev.methods if m not in BASELINES):
            sys.stdout.write("\n" + ev.worst_objects_markdown(method, args.worst))
    if args.json:
        doc = ev.to_dict()
        if sizes is not None:
            doc["by_size"] = {
                "bounds_px": list(bounds),
                "table": {
                    m: {k: [c.to_dict() for c in cls] for k, cls in by_kind.items()}
                    for m, by_kind in sizes.items()
                },
            }
        out_path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=False), "utf-8")
    if args.chart:
        out_path(args.chart).write_bytes(ev.chart_png())


#: Exit code of ``--compare`` when B is worse than A beyond the tolerance.
EXIT_REGRESSION = 1


@dataclass(frozen=True)
class FrameDelta:
    """Clipped paper P and overlap F of one frame under presets A and B."""

    index: int
    scene_kind: str
    p_a: float
    p_b: float
    f_a: float
    f_b: float

    @property
    def dp(self) -> float:
        return self.p_b - self.p_a

    @property
    def df(self) -> float:
        return self.f_b - self.f_a

    @property
    def worst(self) -> float:
        """The larger drop of the two (NaN, a frame without GT objects, counts as 0)."""
        return min(np.nan_to_num(self.dp), np.nan_to_num(self.df))


def _run_compare(args: argparse.Namespace) -> int:
    if args.pred or args.params or args.preset or args.baselines:
        raise WastsegError(
            "--compare A.toml B.toml takes no --pred, --params, --preset or --baselines"
        )
    if not args.recording:
        raise WastsegError("--compare A.toml B.toml needs a recording (REC.mcap)")
    if not (args.tolerance >= 0.0):
        raise WastsegError(f"--tolerance must be >= 0, got {args.tolerance}")
    pa, pb = (Params.load(path) for path in args.compare)
    with open_rec(args.recording, args) as rec:
        bg_a = load_background(rec, args, pa)
        if pb.background == pa.background:
            bg_b = Background(bg_a.model, pb, bg_a.source, bg_a.belt_indices)
        else:
            bg_b = load_background(rec, args, pb)
        gt_of = _ground_truth_source(rec, args)
        indices = [i for i in scene_indices(rec, bg_a) if gt_of(i) is not None]
        if args.frames is not None:
            indices = indices[: max(args.frames, 0)]
        if not indices:
            raise WastsegError(f"{rec.path}: no scene frames with ground truth to score")
        progress = Progress("compare", len(indices))
        predictors = {
            "A": lambda f: run_pipeline(f, bg_a.model, bg_a.params).labels,
            "B": lambda f: run_pipeline(f, bg_b.model, bg_b.params).labels,
        }
        ev = evaluate(
            ((i, rec[i], gt_of(i)) for i in indices),
            predictors,
            progress=lambda _: progress.step(),
        )
    by_method = {m: {r.index: r for r in ev.frames if r.method == m} for m in ("A", "B")}
    deltas = []
    for i, ra in by_method["A"].items():
        rb = by_method["B"][i]
        ma, mb = ra.metrics, rb.metrics
        deltas.append(
            FrameDelta(
                i, ra.scene_kind, ma.paper_clipped, mb.paper_clipped, ma.overlap_f, mb.overlap_f
            )
        )
    deltas.sort(key=lambda d: (d.worst, d.index))
    sa, sb = ev.table["A"]["all"], ev.table["B"]["all"]
    dp = sb.paper_clipped_objects - sa.paper_clipped_objects
    df = sb.overlap_f - sa.overlap_f
    regressed = dp < -args.tolerance or df < -args.tolerance
    order = sorted(by_method["A"])
    delta_ci = bootstrap_delta_ci(
        [by_method["A"][i].metrics for i in order], [by_method["B"][i].metrics for i in order]
    )
    out = sys.stdout
    out.write(f"A = {args.compare[0]}\nB = {args.compare[1]}\n\n")
    out.write(
        "| frame | kind | P clipped A | P clipped B | dP | overlap F A | overlap F B | dF |\n"
    )
    out.write("|---:|---|---:|---:|---:|---:|---:|---:|\n")
    for d in deltas:
        out.write(
            f"| {d.index} | {d.scene_kind} | {_fmt(d.p_a)} | {_fmt(d.p_b)} | {_fmt(d.dp, True)} "
            f"| {_fmt(d.f_a)} | {_fmt(d.f_b)} | {_fmt(d.df, True)} |\n"
        )
    worse = sum(1 for d in deltas if d.worst < -args.tolerance)
    better = sum(
        1
        for d in deltas
        if min(np.nan_to_num(d.dp), np.nan_to_num(d.df)) >= 0
        and max(np.nan_to_num(d.dp), np.nan_to_num(d.df)) > args.tolerance
    )
    out.write(
        f"\nmean clipped P: A {_fmt(sa.paper_clipped_objects)}  B {_fmt(sb.paper_clipped_objects)}"
        f"  dP {_fmt(dp, True)} {_fmt_ci(delta_ci['paper_clipped_objects'])}\n"
        f"mean overlap F: A {_fmt(sa.overlap_f)}  B {_fmt(sb.overlap_f)}  dF {_fmt(df, True)}"
        f" {_fmt_ci(delta_ci['overlap_f'])}\n"
        f"(95% intervals of the change, paired bootstrap over frames: one that holds 0 means "
        f"these frames cannot tell A and B apart)\n"
        f"{len(deltas)} frames: {worse} worse, {better} better beyond {args.tolerance:g}\n"
    )
    verdict = "REGRESSION" if regressed else "ok"
    out.write(
        f"{verdict}: B {'is' if regressed else 'is not'} worse than A beyond the "
        f"tolerance {args.tolerance:g}\n"
    )
    if args.json:
        doc = {
            "a": args.compare[0],
            "b": args.compare[1],
            "tolerance": args.tolerance,
            "regressed": regressed,
            "mean": {
                "paper_clipped": [sa.paper_clipped_objects, sb.paper_clipped_objects],
                "overlap_f": [sa.overlap_f, sb.overlap_f],
            },
            "delta_ci": {k: list(v) for k, v in delta_ci.items()},
            "frames": [
                {
                    "index": d.index,
                    "scene_kind": d.scene_kind,
                    "paper_clipped": [d.p_a, d.p_b],
                    "overlap_f": [d.f_a, d.f_b],
                }
                for d in deltas
            ],
        }
        out_path(args.json).write_text(json.dumps(_json_safe(doc), indent=1), encoding="utf-8")
    return EXIT_REGRESSION if regressed else 0


def _fmt_ci(ci: tuple[float, float]) -> str:
    if any(math.isnan(b) for b in ci):
        return "[—]"
    return f"[{ci[0]:+.3f}, {ci[1]:+.3f}]"


def _fmt(v: float, signed: bool = False) -> str:
    if v is None or math.isnan(v):
        return "—"
    return f"{v:+.3f}" if signed else f"{v:.3f}"


def _json_safe(v):  # noqa: ANN001, ANN202
    if isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_json_safe(x) for x in v]
    return v
