"""Dataset-level summaries of per-frame metrics.

Two averaging conventions coexist in the literature and both are reported, named by what they
average over: the paper's Table 1 averages ``P_i`` over **all objects** of a set
(``*_objects``); the UOIS/OCID evaluation averages P/R/F over **images** (``*_images`` and the
plain ``overlap_*``/``boundary_*``/``pct75`` fields).

Each summary also carries percentile-bootstrap confidence intervals of its headline means,
resampling whole frames (``docs/metrics.md``, "Confidence intervals"): a set of 30 frames holds
a few hundred objects, and the raw ``P_i`` mean moves by points when one small object changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Final

import numpy as np

from wastseg.metrics.frame import ERROR_KINDS, FrameMetrics, _json_float

#: Summary fields that get a confidence interval (:attr:`Summary.ci`).
CI_FIELDS: Final = ("paper_raw_objects", "paper_clipped_objects", "overlap_f", "boundary_f")
#: Confidence level of :attr:`Summary.ci`.
CI_LEVEL: Final = 0.95
#: Bootstrap resamples; the percentile bounds then move by about 0.1 of the interval's width
#: between seeds, which is the precision they are printed with.
CI_RESAMPLES: Final = 2000


@dataclass(frozen=True)
class Summary:
    """Means of :class:`FrameMetrics` over a set of frames.

    Attributes
    ----------
    n_frames, n_objects, n_pred : int
        Frames, GT objects (all frames) and predicted segments (all frames).
    paper_raw_objects, paper_clipped_objects : float
        Mean of ``P_i`` (raw / clipped to [0, 1]) over all GT objects: the paper's number.
        NaN when there is no GT object.
    paper_raw_images, paper_clipped_images : float
        Mean over frames with at least one GT object of the per-frame mean ``P_i``.
    overlap_p, overlap_r, overlap_f, boundary_p, boundary_r, boundary_f, pct75 : float
        Means over frames (UOIS convention; every frame counts, see the edge-case rules).
    pct75_objects : float
        Share of all GT objects whose matched overlap F exceeds the detection threshold.
    n_ok, n_missed, n_merged, n_split, n_boundary : int
        Count of GT objects of each error kind.
    ci : dict
        Field name (:data:`CI_FIELDS`) -> ``(low, high)``, the 95 % percentile-bootstrap
        interval of that mean over resampled frames; NaN bounds when the mean is NaN. Empty
        when the summary was made with ``ci=False``.
    """

    n_frames: int
    n_objects: int
    n_pred: int
    paper_raw_objects: float
    paper_clipped_objects: float
    paper_raw_images: float
    paper_clipped_images: float
    overlap_p: float
    overlap_r: float
    overlap_f: float
    boundary_p: float
    boundary_r: float
    boundary_f: float
    pct75: float
    pct75_objects: float
    n_ok: int
    n_missed: int
    n_merged: int
    n_split: int
    n_boundary: int
    ci: dict[str, tuple[float, float]] = field(default_factory=dict, compare=False)

    @property
    def error_counts(self) -> dict[str, int]:
        """Error kind -> number of GT objects, in :data:`ERROR_KINDS` order."""
        return {k: getattr(self, f"n_{k}") for k in ERROR_KINDS}

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict; NaN becomes ``None`` (also in ``ci``)."""
        out = {k: _json_float(v) for k, v in asdict(self).items() if k != "ci"}
        out["ci"] = {k: [_json_float(lo), _json_float(hi)] for k, (lo, hi) in self.ci.items()}
        return out


def _mean(values: Sequence[float] | np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def summarize(frames: Sequence[FrameMetrics], *, ci: bool = True, seed: int = 0) -> Summary:
    """Average per-frame metrics over a set of frames.

    Parameters
    ----------
    frames : sequence of FrameMetrics
        At least one frame, e.g. every frame of one scene kind (split a dataset by
        ``GroundTruth.scene_kind`` and call this once per kind, or use
        :func:`summarize_groups`).
    ci : bool
        Also compute the bootstrap intervals of :data:`CI_FIELDS` (4 ms for 30 frames, 25 ms
        for 300).
    seed : int
        Seed of the bootstrap's resampling, so a report is reproducible.

    Returns
    -------
    Summary

    Raises
    ------
    ValueError
        If ``frames`` is empty.
    """
    frames = list(frames)
    if not frames:
        raise ValueError("summarize needs at least one FrameMetrics, got none")
    objects = [o for fm in frames for o in fm.objects]
    p = np.array([o.p_paper for o in objects], dtype=np.float64)
    with_gt = [fm for fm in frames if fm.n_gt > 0]
    # pct75 = detected / n_gt per frame, so the pooled share needs no threshold of its own
    detected = sum(round(fm.pct75 * fm.n_gt) for fm in frames)
    pct75_objects = detected / len(objects) if objects else math.nan
    counts = {k: 0 for k in ERROR_KINDS}
    for o in objects:
        counts[o.error] += 1
    return Summary(
        n_frames=len(frames),
        n_objects=len(objects),
        n_pred=sum(fm.n_pred for fm in frames),
        paper_raw_objects=_mean(p),
        paper_clipped_objects=_mean(np.clip(p, 0.0, 1.0)),
        paper_raw_images=_mean([fm.paper_raw for fm in with_gt]),
        paper_clipped_images=_mean([fm.paper_clipped for fm in with_gt]),
        overlap_p=_mean([fm.overlap_p for fm in frames]),
        overlap_r=_mean([fm.overlap_r for fm in frames]),
        overlap_f=_mean([fm.overlap_f for fm in frames]),
        boundary_p=_mean([fm.boundary_p for fm in frames]),
        boundary_r=_mean([fm.boundary_r for fm in frames]),
        boundary_f=_mean([fm.boundary_f for fm in frames]),
        pct75=_mean([fm.pct75 for fm in frames]),
        pct75_objects=pct75_objects,
        n_ok=counts["ok"],
        n_missed=counts["missed"],
        n_merged=counts["merged"],
        n_split=counts["split"],
        n_boundary=counts["boundary"],
        ci=bootstrap_ci(frames, seed=seed) if ci else {},
    )


def bootstrap_ci(
    frames: Sequence[FrameMetrics],
    *,
    level: float = CI_LEVEL,
    n_resamples: int = CI_RESAMPLES,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """Percentile-bootstrap intervals of the summary means in :data:`CI_FIELDS`.

    Frames are the resampling unit: objects of one frame share its lighting, its pile and its
    errors (a merge costs both objects), so resampling objects would understate the spread.
    Each resample draws ``len(frames)`` frames with replacement; the object means are then
    ``sum P_i / sum n`` over the drawn frames, the frame means plain means, exactly as
    :func:`summarize` computes them.

    Parameters
    ----------
    frames : sequence of FrameMetrics
        At least one frame.
    level : float
        Confidence level in (0, 1).
    n_resamples : int
        At least 1.
    seed : int
        Seed of the resampling (``numpy.random.default_rng``).

    Returns
    -------
    dict
        Field -> ``(low, high)``; ``(nan, nan)`` where the mean is undefined (no GT object).
    """
    frames = list(frames)
    idx = _draws(len(frames), level, n_resamples, seed, "bootstrap_ci")
    stats = _resampled(frames, idx)
    return {name: _bounds(stat, level) for name, stat in stats.items()}


def bootstrap_delta_ci(
    frames_a: Sequence[FrameMetrics],
    frames_b: Sequence[FrameMetrics],
    *,
    level: float = CI_LEVEL,
    n_resamples: int = CI_RESAMPLES,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """Paired bootstrap intervals of ``mean(B) - mean(A)`` for :data:`CI_FIELDS`.

    ``frames_a[k]`` and ``frames_b[k]`` are two methods' scores of the same frame; every
    resample draws the same frames for both, so what the frames share (a hard pile, a dark
    object) cancels and the interval is that of the change alone: an interval that holds 0
    says the recording cannot tell A and B apart on that mean.

    Raises
    ------
    ValueError
        If the sequences are empty or differ in length, or on a bad ``level``/``n_resamples``.
    """
    frames_a, frames_b = list(frames_a), list(frames_b)
    if len(frames_a) != len(frames_b):
        raise ValueError(
            f"bootstrap_delta_ci: {len(frames_a)} frames for A but {len(frames_b)} for B; "
            "give both methods' scores of the same frames"
        )
    idx = _draws(len(frames_a), level, n_resamples, seed, "bootstrap_delta_ci")
    sa, sb = _resampled(frames_a, idx), _resampled(frames_b, idx)
    return {name: _bounds(sb[name] - sa[name], level) for name in CI_FIELDS}


def _draws(n_frames: int, level: float, n_resamples: int, seed: int, who: str) -> np.ndarray:
    if n_frames == 0:
        raise ValueError(f"{who} needs at least one FrameMetrics, got none")
    if not 0.0 < level < 1.0:
        raise ValueError(f"{who}: level must be in (0, 1), got {level}")
    if n_resamples < 1:
        raise ValueError(f"{who}: n_resamples must be >= 1, got {n_resamples}")
    return np.random.default_rng(seed).integers(0, n_frames, (n_resamples, n_frames))


def _resampled(frames: Sequence[FrameMetrics], idx: np.ndarray) -> dict[str, np.ndarray]:
    """Each :data:`CI_FIELDS` mean over every resample (row of ``idx``); NaN where undefined."""
    p = [np.array([o.p_paper for o in fm.objects], dtype=np.float64) for fm in frames]
    n = np.array([len(x) for x in p], dtype=np.float64)
    raw = _drawn_mean(np.array([x.sum() for x in p]), n, idx)
    clipped = _drawn_mean(np.array([np.clip(x, 0.0, 1.0).sum() for x in p]), n, idx)
    f = np.array([fm.overlap_f for fm in frames], dtype=np.float64)
    bf = np.array([fm.boundary_f for fm in frames], dtype=np.float64)
    return {
        "paper_raw_objects": raw,
        "paper_clipped_objects": clipped,
        "overlap_f": f[idx].mean(axis=1),
        "boundary_f": bf[idx].mean(axis=1),
    }


def _drawn_mean(sums: np.ndarray, counts: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Per resample (row of ``idx``), the object mean ``sum of sums / sum of counts`` over the
    drawn frames. ``sums`` and ``counts`` hold one row per frame, of one value or one per
    group (e.g. size class); NaN where the drawn frames hold no object (0 / 0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums[idx].sum(axis=1) / counts[idx].sum(axis=1)


def _bounds(stat: np.ndarray, level: float) -> tuple[float, float]:
    stat = stat[~np.isnan(stat)]
    if stat.size == 0:
        return (math.nan, math.nan)
    lo, hi = np.quantile(stat, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return (float(lo), float(hi))


def summarize_groups(
    frames: Sequence[FrameMetrics], groups: Sequence[str], *, ci: bool = True
) -> dict[str, Summary]:
    """:func:`summarize` per group, e.g. per scene kind (``"simple"``, ``"complex"``).

    Parameters
    ----------
    frames : sequence of FrameMetrics
    groups : sequence of str
        Group name of each frame, same length as ``frames``.

    Returns
    -------
    dict[str, Summary]
        Group name -> summary of its frames, in order of first appearance.

    Raises
    ------
    ValueError
        If ``frames`` and ``groups`` differ in length.
    """
    frames = list(frames)
    groups = list(groups)
    if len(frames) != len(groups):
        raise ValueError(f"{len(frames)} frames but {len(groups)} group names; need one each")
    by: dict[str, list[FrameMetrics]] = {}
    for fm, g in zip(frames, groups, strict=True):
        by.setdefault(g, []).append(fm)
    return {g: summarize(fms, ci=ci) for g, fms in by.items()}
