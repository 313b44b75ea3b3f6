"""Per-object measures broken down by object size.

The paper's raw mean is decided by a few small objects (``docs/metrics.md``, section 1): a
120 px sliver inside a 12 000 px segment scores -99 and moves a 2000-object mean by 0.05. A
table by size says which objects a number is about. The default classes are COCO's area
ranges (Lin et al., "Microsoft COCO: Common Objects in Context", ECCV 2014): small below 32²
px, medium below 96², large from there, counted in visible (scored) GT pixels,
:attr:`~wastseg.metrics.ObjectScore.area_px`. The bounds can be chosen, e.g. at the smallest
object a labelling policy keeps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Final

import numpy as np

from wastseg.metrics.frame import ERROR_KINDS, FrameMetrics, _json_float
from wastseg.metrics.summary import CI_LEVEL, CI_RESAMPLES, _bounds, _drawn_mean, _draws

#: COCO's area bounds (px): small < 32², medium < 96², large >= 96².
COCO_AREA_BOUNDS: Final = (32**2, 96**2)
#: Names of the classes that :data:`COCO_AREA_BOUNDS` make.
COCO_AREA_NAMES: Final = ("small", "medium", "large")


@dataclass(frozen=True)
class SizeClass:
    """Per-object means over the GT objects of one size class.

    Attributes
    ----------
    name : str
        ``"small"``/``"medium"``/``"large"`` for COCO's bounds, else ``"300-1000 px"`` style.
    lo_px, hi_px : int or None
        The class holds objects with ``lo_px <= area_px < hi_px``; ``hi_px`` None: no bound.
    n_objects : int
        GT objects in the class.
    share : float
        ``n_objects`` over all objects of the set.
    paper_raw, paper_clipped : float
        Mean ``P_i`` of the class (raw / clipped to [0, 1]); NaN for an empty class.
    raw_cost : float
        ``sum(1 - P_i) / N`` over the class, N all objects of the set: how much of the set's
        raw mean the class loses (the classes' costs sum to ``1 - raw mean``).
    overlap_f : float
        Mean per-object overlap F with the Hungarian partner (0 when unmatched).
    pct75 : float
        Share of the class whose matched overlap F exceeds the detection threshold.
    errors : dict
        Error kind (:data:`ERROR_KINDS`) -> count in the class.
    ci : dict
        ``"paper_raw"`` and ``"paper_clipped"`` -> 95 % percentile-bootstrap interval over
        resampled frames (as :func:`~wastseg.metrics.bootstrap_ci`); NaN bounds for an empty
        class. Empty when made with ``ci=False``.
    """

    name: str
    lo_px: int
    hi_px: int | None
    n_objects: int
    share: float
    paper_raw: float
    paper_clipped: float
    raw_cost: float
    overlap_f: float
    pct75: float
    errors: dict[str, int]
    ci: dict[str, tuple[float, float]] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict; NaN becomes ``None``."""
        out = {k: _json_float(v) for k, v in asdict(self).items() if k not in ("ci", "errors")}
        out["errors"] = dict(self.errors)
        out["ci"] = {k: [_json_float(lo), _json_float(hi)] for k, (lo, hi) in self.ci.items()}
        return out


def parse_size_bounds(text: str) -> tuple[int, ...]:
    """``"coco"`` or comma-separated increasing positive pixel counts, e.g. ``"300,1000"``.

    Raises
    ------
    ValueError
        Naming the text and what is allowed.
    """
    if text.strip().lower() == "coco":
        return COCO_AREA_BOUNDS
    try:
        bounds = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise ValueError(
            f"size bounds {text!r}: give 'coco' or increasing pixel counts like 300,1000,3000"
        ) from None
    check_bounds(bounds)
    return bounds


def check_bounds(bounds: Sequence[int]) -> None:
    """Raise ValueError unless ``bounds`` is a non-empty increasing run of positive ints."""
    b = list(bounds)
    if not b or any(v < 1 for v in b) or any(x >= y for x, y in zip(b, b[1:], strict=False)):
        raise ValueError(
            f"size bounds {b}: need at least one pixel count, each >= 1, strictly increasing"
        )


def class_names(bounds: Sequence[int]) -> list[str]:
    """Names of the ``len(bounds) + 1`` classes ``bounds`` cut."""
    if tuple(bounds) == COCO_AREA_BOUNDS:
        return list(COCO_AREA_NAMES)
    edges = [0, *bounds]
    names = [f"{lo}-{hi} px" for lo, hi in zip(edges, bounds, strict=False)]
    return [*names, f">= {bounds[-1]} px"]


def by_size(
    frames: Sequence[FrameMetrics],
    bounds: Sequence[int] = COCO_AREA_BOUNDS,
    *,
    detect_threshold: float = 0.75,
    ci: bool = True,
    seed: int = 0,
) -> list[SizeClass]:
    """Per-object measures of ``frames`` in the size classes that ``bounds`` cut.

    Parameters
    ----------
    frames : sequence of FrameMetrics
        At least one frame, e.g. one method's frames of one scene kind.
    bounds : sequence of int
        Increasing pixel counts; class ``k`` holds ``bounds[k-1] <= area_px < bounds[k]``.
    detect_threshold : float
        Overlap F above which an object counts towards ``pct75`` (as in
        :func:`~wastseg.metrics.evaluate_frame`).
    ci : bool
        Also bootstrap the intervals of the raw and clipped means (frames resampled whole).
    seed : int
        Seed of the resampling.

    Returns
    -------
    list of SizeClass
        One per class, smallest first; empty classes are kept (with NaN means).

    Raises
    ------
    ValueError
        If ``frames`` is empty or ``bounds`` is not increasing positive pixel counts.

    Examples
    --------
    >>> from wastseg.metrics import evaluate_frame
    >>> gt = np.zeros((40, 60), np.int32); gt[2:38, 2:38] = 1; gt[10:14, 45:49] = 2
    >>> pred = np.zeros_like(gt); pred[2:38, 2:38] = 1; pred[10:14, 40:50] = 1
    >>> [(c.name, c.n_objects, round(c.paper_raw, 2)) for c in by_size([evaluate_frame(pred, gt)])]
    [('small', 1, -81.5), ('medium', 1, 0.97), ('large', 0, nan)]
    """
    check_bounds(bounds)
    frames = list(frames)
    if not frames:
        raise ValueError("by_size needs at least one FrameMetrics, got none")
    edges = np.array([0, *bounds], np.int64)
    # per frame and class: object count, sum of P_i, sum of clipped P_i
    n_cls = len(edges)
    cnt = np.zeros((len(frames), n_cls))
    raw = np.zeros((len(frames), n_cls))
    clip = np.zeros((len(frames), n_cls))
    per_class: list[list] = [[] for _ in range(n_cls)]
    for k, fm in enumerate(frames):
        for o in fm.objects:
            c = int(np.searchsorted(edges, o.area_px, side="right")) - 1
            per_class[c].append(o)
            cnt[k, c] += 1
            raw[k, c] += o.p_paper
            clip[k, c] += min(max(o.p_paper, 0.0), 1.0)
    total = int(cnt.sum())
    intervals: list[dict[str, tuple[float, float]]] = [{} for _ in range(n_cls)]
    if ci:
        idx = _draws(len(frames), CI_LEVEL, CI_RESAMPLES, seed, "by_size")
        # (resamples, classes)
        raw_b, clip_b = _drawn_mean(raw, cnt, idx), _drawn_mean(clip, cnt, idx)
        for c in range(n_cls):
            intervals[c] = {
                "paper_raw": _bounds(raw_b[:, c], CI_LEVEL),
                "paper_clipped": _bounds(clip_b[:, c], CI_LEVEL),
            }
    out = []
    for c, (name, objs) in enumerate(zip(class_names(bounds), per_class, strict=True)):
        p = np.array([o.p_paper for o in objs], np.float64)
        f = np.array([o.overlap_f for o in objs], np.float64)
        errors = {kind: 0 for kind in ERROR_KINDS}
        for o in objs:
            errors[o.error] += 1
        n = len(objs)
        out.append(
            SizeClass(
                name=name,
                lo_px=int(edges[c]),
                hi_px=int(bounds[c]) if c < len(bounds) else None,
                n_objects=n,
                share=n / total if total else math.nan,
                paper_raw=float(p.mean()) if n else math.nan,
                paper_clipped=float(np.clip(p, 0.0, 1.0).mean()) if n else math.nan,
                raw_cost=float((1.0 - p).sum() / total) if total else math.nan,
                overlap_f=float(f.mean()) if n else math.nan,
                pct75=float(np.count_nonzero(f > detect_threshold) / n) if n else math.nan,
                errors=errors,
                ci=intervals[c],
            )
        )
    return out
