"""Score segmentation methods on frames with ground truth and build the Table-1-style report.

A *predictor* is any callable ``frame -> (H, W) int labels``; the pipeline with a preset and the
baselines on the pipeline's foreground are predictors (see :mod:`wastseg.cli.eval`). Everything
here is method-agnostic so that the same code scores every row of the table.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import cv2
import numpy as np

from wastseg.metrics import (
    COCO_AREA_BOUNDS,
    FrameMetrics,
    ObjectScore,
    SizeClass,
    Summary,
    by_size,
    evaluate_frame,
    summarize,
    summarize_groups,
)
from wastseg.types import Frame, GroundTruth

Predictor = Callable[[Frame], np.ndarray]

#: Columns of the table: (Summary attribute, header, format).
TABLE_COLUMNS: Final = (
    ("paper_raw_objects", "P raw", "{:.2%}"),
    ("paper_clipped_objects", "P clipped", "{:.2%}"),
    ("overlap_f", "overlap F", "{:.3f}"),
    ("boundary_f", "boundary F", "{:.3f}"),
    ("pct75", "%75", "{:.1%}"),
)
#: Columns followed by their bootstrap interval (``Summary.ci``) in the markdown table.
CI_COLUMNS: Final = ("paper_raw_objects", "paper_clipped_objects")


@dataclass(frozen=True)
class FrameResult:
    """One method's score on one frame."""

    index: int
    timestamp_ns: int
    scene_kind: str
    method: str
    metrics: FrameMetrics


@dataclass(frozen=True)
class Evaluation:
    """Per-frame scores of every method and their summaries by scene kind.

    Attributes
    ----------
    methods : tuple of str
        In the order they were given.
    frames : tuple of FrameResult
    table : dict
        ``table[method][kind]`` -> :class:`~wastseg.metrics.Summary`; kind ``"all"`` spans
        every frame.
    """

    methods: tuple[str, ...]
    frames: tuple[FrameResult, ...]
    table: dict[str, dict[str, Summary]] = field(default_factory=dict)

    @property
    def kinds(self) -> list[str]:
        """Scene kinds present, ``simple`` and ``complex`` first, then ``all``."""
        present = {f.scene_kind for f in self.frames}
        order = [k for k in ("simple", "complex") if k in present]
        return order + sorted(present - set(order)) + ["all"]

    def to_dict(self) -> dict[str, Any]:
        return {
            "methods": list(self.methods),
            "table": {
                m: {k: s.to_dict() for k, s in by_kind.items()} for m, by_kind in self.table.items()
            },
            "frames": [
                {
                    "index": f.index,
                    "timestamp_ns": f.timestamp_ns,
                    "scene_kind": f.scene_kind,
                    "method": f.method,
                    **f.metrics.to_dict(),
                }
                for f in self.frames
            ],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    def to_markdown(self) -> str:
        """The Table-1-style table: one row per (scene kind, method).

        The paper metric's columns are each followed by their 95 % interval, bootstrapped over
        frames (``docs/metrics.md``, "Confidence intervals").
        """
        head = ["scene kind", "method", "frames", "objects"]
        for a, h, _ in TABLE_COLUMNS:
            head += [h, f"{h} 95% CI"] if a in CI_COLUMNS else [h]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for kind in self.kinds:
            for m in self.methods:
                s = self.table[m].get(kind)
                if s is None:
                    continue
                cells = [kind, m, str(s.n_frames), str(s.n_objects)]
                for a, _, f in TABLE_COLUMNS:
                    cells.append(_fmt(getattr(s, a), f))
                    if a in CI_COLUMNS:
                        cells.append(_fmt_ci(s.ci.get(a)))
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def worst_frames(self, method: str, n: int = 10) -> list[FrameResult]:
        """Frames of ``method`` sorted by clipped paper metric, worst first."""
        rows = [
            f for f in self.frames if f.method == method and not math.isnan(f.metrics.paper_clipped)
        ]
        return sorted(rows, key=lambda f: f.metrics.paper_clipped)[:n]

    def worst_objects(self, method: str, n: int = 10) -> list[tuple[FrameResult, ObjectScore]]:
        """The ``n`` objects of ``method`` with the lowest paper ``P_i``, worst first.

        These decide the raw mean (``docs/metrics.md``, section 1): each costs ``(1 - P_i) /
        n_objects`` of it. Ties keep frame order, then ``gt_id`` order.
        """
        rows = [(f, o) for f in self.frames if f.method == method for o in f.metrics.objects]
        return sorted(rows, key=lambda r: r[1].p_paper)[: max(n, 0)]

    def worst_objects_markdown(self, method: str, n: int = 10) -> str:
        """:meth:`worst_objects` as a table: frame, log time, kind, GT id, area, P_i, error,
        and the share of the set's raw mean that the object costs."""
        total = sum(len(f.metrics.objects) for f in self.frames if f.method == method)
        lines = [
            f"Objects that cost {method}'s raw paper mean most ({total} objects):",
            "",
            "| frame | log time ns | kind | GT id | area px | P_i | error | cost of the raw mean |",
            "|---:|---:|---|---:|---:|---:|---|---:|",
        ]
        for f, o in self.worst_objects(method, n):
            lines.append(
                f"| {f.index} | {f.timestamp_ns} | {f.scene_kind} | {o.gt_id} | {o.area_px} "
                f"| {o.p_paper:.2f} | {o.error} | {(1.0 - o.p_paper) / total:.4f} |"
            )
        return "\n".join(lines) + "\n"

    def by_size(
        self, bounds: Sequence[int] = COCO_AREA_BOUNDS, *, ci: bool = True
    ) -> dict[str, dict[str, list[SizeClass]]]:
        """Per-object measures by object size (:func:`wastseg.metrics.by_size`) for every
        method and scene kind: ``[method][kind]`` -> classes, smallest first; kind ``"all"``
        spans every frame."""
        out: dict[str, dict[str, list[SizeClass]]] = {}
        for m in self.methods:
            mine = [f for f in self.frames if f.method == m]
            out[m] = {}
            for kind in self.kinds:
                fms = [f.metrics for f in mine if kind == "all" or f.scene_kind == kind]
                if fms:
                    out[m][kind] = by_size(fms, bounds, ci=ci)
        return out

    def by_size_markdown(
        self,
        bounds: Sequence[int] = COCO_AREA_BOUNDS,
        table: dict[str, dict[str, list[SizeClass]]] | None = None,
    ) -> str:
        """:meth:`by_size` as a table: one row per (scene kind, method, size class), with the
        share of the set's raw mean that each class costs. ``table``: :meth:`by_size` of
        these ``bounds`` when the caller has it already."""
        coco = tuple(bounds) == COCO_AREA_BOUNDS
        title = (
            "By object size (visible GT px; COCO areas: small < 32², medium < 96², large):"
            if coco
            else "By object size (visible GT px):"
        )
        head = (
            "| scene kind | method | size | objects | share | P raw | P raw 95% CI | P clipped "
            "| overlap F | %75 | cost of the raw mean | missed | merged | split |"
        )
        lines = [title, "", head, "|---|---|---|" + "---:|" * 3 + "---|" + "---:|" * 7]
        table = self.by_size(bounds) if table is None else table
        for kind in self.kinds:
            for m in self.methods:
                for c in table[m].get(kind, []):
                    cells = [
                        kind,
                        m,
                        c.name,
                        str(c.n_objects),
                        _fmt(c.share, "{:.1%}"),
                        _fmt(c.paper_raw, "{:.2%}"),
                        _fmt_ci(c.ci.get("paper_raw")),
                        _fmt(c.paper_clipped, "{:.2%}"),
                        _fmt(c.overlap_f, "{:.3f}"),
                        _fmt(c.pct75, "{:.1%}"),
                        _fmt(c.raw_cost, "{:.4f}"),
                        str(c.errors["missed"]),
                        str(c.errors["merged"]),
                        str(c.errors["split"]),
                    ]
                    lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def chart_png(
        self, metric: str = "paper_clipped_objects", size: tuple[int, int] = (720, 420)
    ) -> bytes:
        """A grouped bar chart (kinds x methods) of one summary metric, as PNG bytes.

        Metrics with a bootstrap interval (``Summary.ci``) get it drawn as a whisker.
        """
        return _bar_chart(self, metric, size)


def _fmt(v: float, f: str) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f.format(v)


def _fmt_ci(ci: tuple[float, float] | None) -> str:
    if ci is None or any(math.isnan(b) for b in ci):
        return "—"
    return f"[{ci[0]:.1%}, {ci[1]:.1%}]"


def evaluate(
    items: Iterable[tuple[int, Frame, GroundTruth]],
    predictors: Mapping[str, Predictor],
    *,
    boundary_tol_px: float | None = None,
    valid_only: bool = False,
    progress: Callable[[int], None] | None = None,
) -> Evaluation:
    """Run every predictor on every frame and score it against the ground truth.

    Parameters
    ----------
    items : iterable of (index, Frame, GroundTruth)
        Frames with ground truth; belt-only frames (``scene_kind == "belt"``) are skipped.
    predictors : mapping of name -> callable
        Each returns (H, W) integer labels for a frame, 0 = background.
    boundary_tol_px : float, optional
        Boundary tolerance; default 3 px at 640x480, scaled with the image diagonal.
    valid_only : bool
        Score only pixels with valid depth: for ground truth that is undefined where the sensor
        gave no depth (mOSD sets those pixels to 0), so a method is neither rewarded nor
        punished there.
    progress : callable, optional
        Called with the number of frames done after each frame.

    Returns
    -------
    Evaluation
    """
    if not predictors:
        raise ValueError("no method to evaluate")
    rows: list[FrameResult] = []
    done = 0
    for index, frame, gt in items:
        if gt.scene_kind == "belt":
            continue
        if gt.labels.shape != frame.shape:
            raise ValueError(
                f"frame {index}: ground truth (shape {gt.labels.shape}) and depth "
                f"(shape {frame.shape}) differ in size"
            )
        for name, predict in predictors.items():
            labels = np.asarray(predict(frame))
            valid = frame.depth > 0 if valid_only else None
            m = evaluate_frame(labels, gt.labels, valid, boundary_tol_px=boundary_tol_px)
            rows.append(FrameResult(index, frame.timestamp_ns, gt.scene_kind, name, m))
        done += 1
        if progress is not None:
            progress(done)
    return summarize_evaluation(tuple(predictors), rows)


def summarize_evaluation(methods: Sequence[str], rows: Sequence[FrameResult]) -> Evaluation:
    """Build the per-method, per-kind summaries of already scored frames."""
    table: dict[str, dict[str, Summary]] = {}
    for m in methods:
        mine = [r for r in rows if r.method == m]
        groups = summarize_groups([r.metrics for r in mine], [r.scene_kind for r in mine])
        if mine:
            groups["all"] = summarize([r.metrics for r in mine])
        table[m] = groups
    return Evaluation(tuple(methods), tuple(rows), table)


_PALETTE: Final = [
    (66, 133, 244),
    (234, 67, 53),
    (251, 188, 5),
    (52, 168, 83),
    (155, 89, 182),
    (128, 128, 128),
    (0, 172, 193),
]


def _bar_chart(ev: Evaluation, metric: str, size: tuple[int, int]) -> bytes:
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    kinds = [k for k in ev.kinds if k != "all"] or ["all"]
    left, right, top, bottom = 60, 20, 40, 70
    plot_w, plot_h = w - left - right, h - top - bottom
    values = [
        [
            getattr(ev.table[m].get(k), metric, math.nan) if ev.table[m].get(k) else math.nan
            for m in ev.methods
        ]
        for k in kinds
    ]
    intervals = [
        [
            ev.table[m][k].ci.get(metric, (math.nan, math.nan))
            if ev.table[m].get(k)
            else (math.nan, math.nan)
            for m in ev.methods
        ]
        for k in kinds
    ]
    lows = [v for row in values for v in row] + [c[0] for row in intervals for c in row]
    lo = min(0.0, np.nanmin(lows) if not np.all(np.isnan(lows)) else 0.0)
    hi = 1.0

    def y_of(v: float) -> int:
        return int(top + plot_h * (hi - v) / (hi - lo))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for t in np.linspace(lo, hi, 6):
        y = y_of(t)
        cv2.line(img, (left, y), (w - right, y), (225, 225, 225), 1)
        cv2.putText(img, f"{t:.1f}", (8, y + 4), font, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
    cv2.line(img, (left, y_of(0.0)), (w - right, y_of(0.0)), (0, 0, 0), 1)
    group_w = plot_w / len(kinds)
    bar_w = max(4, int(group_w * 0.8 / max(1, len(ev.methods))))
    for gi, kind in enumerate(kinds):
        x0 = int(left + gi * group_w + group_w * 0.1)
        for mi, v in enumerate(values[gi]):
            if math.isnan(v):
                continue
            colour = _PALETTE[mi % len(_PALETTE)][::-1]
            x = x0 + mi * bar_w
            cv2.rectangle(
                img,
                (x, min(y_of(v), y_of(0.0))),
                (x + bar_w - 2, max(y_of(v), y_of(0.0))),
                colour,
                -1,
            )
            c_lo, c_hi = intervals[gi][mi]
            if not (math.isnan(c_lo) or math.isnan(c_hi)):  # the 95 % interval, as a whisker
                xc = x + (bar_w - 2) // 2
                for yy in (y_of(c_lo), y_of(c_hi)):
                    cv2.line(img, (xc - 3, yy), (xc + 3, yy), (0, 0, 0), 1)
                cv2.line(img, (xc, y_of(c_hi)), (xc, y_of(c_lo)), (0, 0, 0), 1)
        cv2.putText(img, kind, (x0, h - bottom + 18), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for mi, m in enumerate(ev.methods):
        x = left + (mi % 4) * 160
        y = h - 30 + (mi // 4) * 16
        cv2.rectangle(img, (x, y - 9), (x + 10, y + 1), _PALETTE[mi % len(_PALETTE)][::-1], -1)
        cv2.putText(img, m, (x + 14, y), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, metric, (left, 24), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()
