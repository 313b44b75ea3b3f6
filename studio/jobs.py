"""Long work the worker runs a step at a time: learning the belt, applying params to all frames.

A job is advanced by the worker thread only (:meth:`Job.step`); between steps the worker
serves interactive requests, so the view stays live while a recording is processed. A job of
the same :attr:`Job.kind` submitted later cancels the earlier one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from studio.sources import Source
from wastseg.background import GmmModel, fit_gmm
from wastseg.errors import WastsegError
from wastseg.metrics import (
    FrameMetrics,
    SizeClass,
    Summary,
    by_size,
    evaluate_frame,
    summarize,
    summarize_groups,
)
from wastseg.params import BackgroundParams, Params
from wastseg.pipeline import run


class Job:
    """Base class: progress ``count`` of ``total``, ``done``, ``cancelled``, one-line ``error``.

    ``on_progress(job)`` (set by the worker) is called as work advances.
    """

    kind = ""

    def __init__(self, total: int, label: str) -> None:
        self.total = int(total)
        self.label = label
        self.count = 0
        self.done = False
        self.cancelled = False
        self.error = ""
        self.started = time.monotonic()
        self.on_progress: Callable[[Job], None] = lambda job: None

    @property
    def fraction(self) -> float:
        return 1.0 if self.total <= 0 else min(self.count / self.total, 1.0)

    def cancel(self) -> None:
        self.cancelled = True

    def step(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class LearnBackground(Job):
    """Fit the belt GMM on frames of a recording; ``on_done(model, description)`` at the end.

    One :meth:`step` runs the whole fit (:func:`wastseg.background.fit_gmm` takes the frames
    as a stream), reporting progress frame by frame.
    """

    kind = "background"

    def __init__(
        self,
        source: Source,
        indices: Sequence[int],
        params: BackgroundParams,
        on_done: Callable[[GmmModel, str], None],
    ) -> None:
        super().__init__(len(indices), f"learning the belt from {len(indices)} frames")
        self.source, self.indices, self.params, self.on_done = (
            source,
            list(indices),
            params,
            on_done,
        )

    def _frames(self):  # noqa: ANN202 - a generator of Frames
        for i in self.indices:
            if self.cancelled:
                return
            yield self.source.rec[i]
            self.count += 1
            self.on_progress(self)

    def step(self) -> None:
        try:
            model = fit_gmm(self._frames(), self.params)
            if not self.cancelled:
                self.on_done(model, f"{self.source.name}: {len(self.indices)} belt frames")
        except WastsegError as exc:
            self.error = str(exc)
        finally:
            self.done = True
            self.on_progress(self)


@dataclass(frozen=True)
class FrameRow:
    """One frame of :class:`ApplyAll`: objects found, pipeline time, metrics when GT exists."""

    index: int
    n_objects: int
    ms: float
    scene_kind: str | None
    metrics: FrameMetrics | None
    error: str = ""


class ApplyAll(Job):
    """Run the pipeline with fixed params and model on frames of a recording, one per step.

    Frames are read straight from the recording (not the view's frame cache) and run without
    the stage cache, so the interactive view keeps its cached stages.
    """

    kind = "apply"

    def __init__(self, source: Source, indices: Sequence[int], params: Params, model: Any) -> None:
        super().__init__(len(indices), f"applying the parameters to {len(indices)} frames")
        self.source, self.indices, self.params, self.model = source, list(indices), params, model
        self.rows: list[FrameRow] = []

    def step(self) -> None:
        if self.count >= self.total:
            self.done = True
            return
        i = self.indices[self.count]
        try:
            frame = self.source.rec[i]
            t0 = time.perf_counter()
            result = run(frame, self.model, self.params)
            ms = (time.perf_counter() - t0) * 1000.0
            gt = self.source.ground_truth(i)
            m = evaluate_frame(result.labels, gt.labels) if gt is not None else None
            kind = gt.scene_kind if gt is not None else None
            self.rows.append(FrameRow(i, len(result.objects), ms, kind, m))
        except WastsegError as exc:
            self.rows.append(FrameRow(i, 0, 0.0, None, None, str(exc)))
        self.count += 1
        self.done = self.count >= self.total
        self.on_progress(self)

    def summary(self, ci: bool = True) -> dict[str, Summary]:
        """Metrics summary per scene kind and ``"all"`` (frames with ground truth only);
        ``ci``: with the bootstrap intervals (25 ms for 300 frames)."""
        rows = [r for r in self.rows if r.metrics is not None]
        if not rows:
            return {}
        metrics = [r.metrics for r in rows]
        out = summarize_groups(metrics, [r.scene_kind or "?" for r in rows], ci=ci)
        out["all"] = summarize(metrics, ci=ci)
        return out

    def by_size(self) -> list[SizeClass]:
        """The frames' per-object scores by object size (COCO's areas), all scene kinds
        together; empty without ground truth."""
        metrics = [r.metrics for r in self.rows if r.metrics is not None]
        return by_size(metrics, ci=False) if metrics else []


class SaveModel(Job):
    """Write the belt model to a path (already checked to be inside the work folder)."""

    kind = "save-model"

    def __init__(self, model: GmmModel, path: Path, notify: Callable[[str], None]) -> None:
        super().__init__(1, f"saving {path.name}")
        self.model, self.path, self.notify = model, path, notify

    def step(self) -> None:
        try:
            self.model.save(self.path)
            self.notify(f"saved belt model {self.path.name}")
        except (OSError, WastsegError) as exc:
            self.error = f"{self.path}: cannot save ({exc})"
            self.notify(self.error)
        self.count, self.done = 1, True


class LoadModel(Job):
    """Load a saved belt model; ``on_done(model, description)``."""

    kind = "load-model"

    def __init__(self, path: Path, on_done: Callable[[GmmModel, str], None]) -> None:
        super().__init__(1, f"loading {path.name}")
        self.path, self.on_done = path, on_done

    def step(self) -> None:
        try:
            self.on_done(GmmModel.load(self.path), str(self.path.name))
        except WastsegError as exc:
            self.error = str(exc)
        self.count, self.done = 1, True


@dataclass(frozen=True)
class FailureRow:
    """One labeled frame of :class:`ScanFailures`: where it is and how it scored."""

    source: int
    index: int
    metrics: FrameMetrics


class ScanFailures(Job):
    """Per-frame metrics of the labeled frames of the open recordings, one frame per step.

    Parameters
    ----------
    sources : sequence of Source
        All open recordings; ``frames`` indexes into them.
    frames : sequence of (int, int)
        ``(source, frame)`` pairs that have ground truth.
    params : Params
    model : GmmModel, PlaneModel or None
    """

    kind = "failures"

    def __init__(
        self,
        sources: Sequence[Source],
        frames: Sequence[tuple[int, int]],
        params: Params,
        model: Any,
    ) -> None:
        super().__init__(len(frames), f"scoring {len(frames)} labeled frames")
        self.sources, self.frames, self.params, self.model = (
            list(sources),
            list(frames),
            params,
            model,
        )
        self.rows: list[FailureRow] = []

    def step(self) -> None:
        if self.count >= self.total:
            self.done = True
            return
        k, i = self.frames[self.count]
        src = self.sources[k]
        try:
            gt = src.ground_truth(i)
            if gt is not None:
                result = run(src.rec[i], self.model, self.params)
                self.rows.append(FailureRow(k, i, evaluate_frame(result.labels, gt.labels)))
        except WastsegError as exc:
            self.error = str(exc)
        self.count += 1
        self.done = self.count >= self.total
        self.on_progress(self)

    def worst_first(self) -> list[FailureRow]:
        """Rows by clipped paper P, worst first (ties: lower overlap F first, then order)."""
        return sorted(self.rows, key=lambda r: (r.metrics.paper_clipped, r.metrics.overlap_f))


def labeled_frames(sources: Sequence[Source]) -> list[tuple[int, int]]:
    """``(source, frame)`` of every non-belt frame with ground truth of the open recordings."""
    out = []
    for k, src in enumerate(sources):
        if not src.has_ground_truth:
            continue
        belt = set(src.rec.belt_indices())
        out += [
            (k, i) for i in range(len(src)) if i not in belt and src.ground_truth(i) is not None
        ]
    return out


class _Cancelled(Exception):
    """Raised in the tuning callback to end the study when the job is cancelled."""


class Tune(Job):
    """Run :func:`wastseg.tune.tune` on labeled frames (over ``space``, default the library's
    default space); then score start and best on the worst.

    The study runs in a thread of its own, so the worker keeps rendering; :meth:`step` only
    waits a little for it. ``count`` advances trial by trial; cancelling ends the study after
    the trial running. At the end :attr:`result` holds the :class:`~wastseg.tune.TuneResult`
    and :attr:`before_after` ``(source, frame, start P, best P)`` for the (up to)
    :attr:`n_worst` frames the start params do worst on.
    """

    kind = "tune"
    n_worst = 3

    def __init__(
        self,
        sources: Sequence[Source],
        frames: Sequence[tuple[int, int]],
        params: Params,
        model: Any,
        trials: int,
        seed: int = 0,
        space: Sequence[str] | None = None,
    ) -> None:
        super().__init__(int(trials), f"tuning: {trials} trials on {len(frames)} labeled frames")
        self.sources, self.frames, self.params, self.model = (
            list(sources),
            list(frames),
            params,
            model,
        )
        self.trials, self.seed = int(trials), int(seed)
        self.space = list(space) if space else None  # None: wastseg.tune's default space
        self.result: Any = None
        self.before_after: list[tuple[int, int, float, float]] = []
        self._thread: threading.Thread | None = None

    def step(self) -> None:
        if self._thread is None:
            thread = threading.Thread(target=self._run, name="studio-tune", daemon=True)
            thread.start()
            self._thread = thread
        self._thread.join(0.05)
        if not self._thread.is_alive():
            self.done = True

    def _run(self) -> None:
        from wastseg.tune import tune  # optuna loads only when a study runs

        def progress(trial: Any, best: float) -> None:
            if self.cancelled:
                raise _Cancelled
            self.count = min(self.count + 1, self.total)
            self.on_progress(self)

        try:
            items = [
                (self.sources[k].rec[i], self.sources[k].ground_truth(i)) for k, i in self.frames
            ]
            result = tune(
                items,
                self.model,
                self.params,
                trials=self.trials,
                space=self.space,
                seed=self.seed,
                callback=progress,
            )
            scores = []
            for (k, i), (frame, gt) in zip(self.frames, items, strict=True):
                before = evaluate_frame(run(frame, self.model, self.params).labels, gt.labels)
                scores.append((before.paper_clipped, k, i, frame, gt))
            scores.sort(key=lambda s: s[0])
            for p0, k, i, frame, gt in scores[: self.n_worst]:
                after = run(frame, self.model, result.best_params).labels
                self.before_after.append((k, i, p0, evaluate_frame(after, gt.labels).paper_clipped))
            self.result = result
        except _Cancelled:
            self.cancelled = True
        except (WastsegError, ValueError) as exc:
            self.error = f"tuning failed: {exc}"
