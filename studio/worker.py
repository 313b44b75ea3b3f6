"""The one thread that computes: renders the newest view, resolves clicks, advances jobs.

GUI callbacks only write to :class:`~studio.state.StudioState` and wake the worker. The worker
then takes a snapshot of the state (:meth:`StudioState.view`); views that arrived while it was
busy are never rendered (the newest wins, stale work is dropped, like nerfstudio's single
``next_action`` slot). A render runs the pipeline with the stage cache (only the stages whose
parameters changed re-run) and publishes the scene inside ``server.atomic()``.

Between renders the worker advances the current job (:mod:`studio.jobs`) one step and plays
the recording at the chosen rate.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from studio.state import StudioState, View
from wastseg import viz
from wastseg.blame import blame
from wastseg.cache import StageCache
from wastseg.errors import WastsegError
from wastseg.metrics import FrameMetrics, evaluate_frame
from wastseg.pipeline import PipelineResult, run
from wastseg.types import Frame, GroundTruth


@dataclass(frozen=True)
class RenderStats:
    """What one render cost and sent.

    Attributes
    ----------
    version : int
        State version the render covers.
    source, frame : int
    ran : tuple of str
        Pipeline stages computed (the others came from the stage cache).
    stage_ms : dict[str, float]
        Per-stage milliseconds of this run.
    pipeline_ms, scene_ms, metrics_ms, total_ms : float
        Server-side time of the pipeline, of building and queueing the scene update, of the
        ground-truth metrics, and of the whole render (including reading the frame).
    sent : Counter
        Scene updates sent (``points``, ``colours``, ``image:<layer>``, ...).
    """

    version: int
    source: int
    frame: int
    ran: tuple[str, ...]
    stage_ms: dict[str, float]
    pipeline_ms: float
    scene_ms: float
    metrics_ms: float
    total_ms: float
    sent: Counter[str] = field(default_factory=Counter)


@dataclass(frozen=True)
class Rendered:
    """The view on screen: what a click is resolved against."""

    view: View
    frame: Frame
    result: PipelineResult | None
    gt: GroundTruth | None
    metrics: FrameMetrics | None
    #: Stage blame of every erroneous GT object (:func:`wastseg.blame.blame`), with GT only.
    blames: tuple[Any, ...] = ()


@dataclass(frozen=True)
class _Ray:
    origin: tuple[float, ...]
    direction: tuple[float, ...]
    on_image: bool


class Publisher(Protocol):
    """What the worker tells the app (:class:`studio.app.Studio` implements it)."""

    def publish_scene(self, rendered: Rendered) -> Counter[str]: ...

    def publish_panels(self, rendered: Rendered, stats: RenderStats, error: str) -> None: ...

    def publish_pick(
        self, rendered: Rendered, pick: Any, xy: Any, info: viz.PixelInfo | None, point: Any
    ) -> None: ...

    def publish_job(self, job: Any) -> None: ...

    def sync(self, view: View) -> None: ...


class Worker:
    """See the module docstring.

    Parameters
    ----------
    state : StudioState
    publisher : Publisher
    atomic : callable
        Returns the context manager scene updates are grouped in (``server.atomic``).
    cache : StageCache, optional
    """

    def __init__(
        self,
        state: StudioState,
        publisher: Publisher,
        atomic: Callable[[], AbstractContextManager[Any]] = contextlib.nullcontext,
        cache: StageCache | None = None,
    ) -> None:
        self.state = state
        self.publisher = publisher
        self.atomic = atomic
        self.cache = cache if cache is not None else StageCache(max_entries=96)
        self.rendered: Rendered | None = None
        self.stats: RenderStats | None = None
        self.history: list[RenderStats] = []
        self.errors: list[str] = []
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._done_version = -1
        #: True while the worker steps a job and publishes its progress: a job can finish
        #: (and drop out of the queue) before its final state reaches the panels.
        self._in_job = False
        self.picks: list[tuple[int, int] | None] = []
        self._last_view: View | None = None
        self._last_version = -1
        self._next_tick = 0.0
        self._judged_key: tuple[Any, Any] | None = None
        self._judged: tuple[Any, tuple[Any, ...]] = (None, ())
        self._thread = threading.Thread(target=self._loop, name="studio-worker", daemon=True)
        state.on_change = self.wake

    # -- control -------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def wake(self) -> None:
        self._wake.set()

    def wait_rendered(self, version: int | None = None, timeout: float = 30.0) -> bool:
        """Block until a render covering state ``version`` (default: the current one) is
        published, picks included. Returns False on timeout."""
        version = self.state.version if version is None else version
        with self._cond:
            return self._cond.wait_for(lambda: self._done_version >= version, timeout)

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until no job is left and the current state is rendered."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (
                self.state.current_job() is None
                and not self._in_job
                and self.wait_rendered(timeout=0.05)
                and not self._in_job
            ):
                return True
            time.sleep(0.02)
        return False

    # -- the loop ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self._timeout())
            self._wake.clear()
            if self._stop.is_set():
                break
            try:
                self._tick()
            except Exception as exc:  # keep the worker alive; say what broke
                self._report_crash(exc)

    def _timeout(self) -> float | None:
        if self.state.current_job() is not None:
            return 0.0
        if self.state.playing:
            return max(self._next_tick - time.monotonic(), 0.0)
        return None

    def _tick(self) -> None:
        st = self.state
        if st.playing and time.monotonic() >= self._next_tick:
            self._next_tick = time.monotonic() + 1.0 / st.fps
            st.step(1, wrap=True)
        version = st.version
        view = st.view()
        if version != self._last_version:
            self.publisher.sync(view)
        if view != self._last_view:
            self._render(version, view)
        pick = st.take_pick()
        if pick is not None and self.rendered is not None:
            self._pick(pick)
        self._last_version = version
        with self._cond:
            self._done_version = max(self._done_version, version)
            self._cond.notify_all()
        job = st.current_job()
        if job is not None and not self._wake.is_set():
            self._in_job = True
            try:
                job.on_progress = self.publisher.publish_job
                job.step()
                if job.done or job.cancelled:
                    self.publisher.publish_job(job)
            finally:
                self._in_job = False

    def _render(self, version: int, view: View) -> None:
        st = self.state
        t0 = time.perf_counter()
        src = st.sources[view.source]
        error = ""
        result = metrics = None
        ran: tuple[str, ...] = ()
        stage_ms: dict[str, float] = {}
        frame = src.frame(view.frame)
        gt = src.ground_truth(view.frame)
        model = st.pipeline_model(view)
        t1 = time.perf_counter()
        if view.params.background.mode == "gmm" and model is None:
            job = st.current_job()
            if job is not None and job.kind == "background":
                error = f"{job.label} ..."
            else:
                error = "no belt model yet: learn or load one (Belt tab), or use a plane"
        else:
            try:
                result = run(frame, model, view.params, self.cache)
                ran, stage_ms = result.ran, dict(result.timings_ms)
                if st.labeling is not None:  # the session's labels on a frame being labeled
                    result = st.labeling.overlay(view, result)
            except WastsegError as exc:
                error = str(exc)
        t2 = time.perf_counter()
        rendered = Rendered(view, frame, result, gt, None)
        with self.atomic():
            sent = self.publisher.publish_scene(rendered)
        t3 = time.perf_counter()
        blames: tuple[Any, ...] = ()
        if result is not None and gt is not None:
            metrics, blames = self._judge(result, gt)
        t4 = time.perf_counter()
        self.rendered = Rendered(view, frame, result, gt, metrics, blames)
        self._last_view = view
        stats = RenderStats(
            version,
            view.source,
            view.frame,
            ran,
            stage_ms,
            (t2 - t1) * 1000.0,
            (t3 - t2) * 1000.0,
            (t4 - t3) * 1000.0,
            (t4 - t0) * 1000.0,
            sent,
        )
        self.stats = stats
        self.history = (self.history + [stats])[-200:]
        with self.atomic():
            self.publisher.publish_panels(self.rendered, stats, error or st.message)

    def _judge(
        self, result: PipelineResult, gt: GroundTruth
    ) -> tuple[FrameMetrics, tuple[Any, ...]]:
        """Metrics and stage blame of the frame on screen; the same objects again while its
        labels and ground truth stay the same objects (so the scene re-sends nothing)."""
        last = self._judged_key
        if last is None or last[0] is not result.labels or last[1] is not gt:
            metrics = evaluate_frame(result.labels, gt.labels)
            try:
                blames = tuple(blame(result, gt))
            except ValueError as exc:
                self.errors.append(f"blame: {exc}")
                blames = ()
            self._judged_key, self._judged = (result.labels, gt), (metrics, blames)
        return self._judged

    def _pick(self, pick: Any) -> None:
        r = self.rendered
        assert r is not None
        try:
            xy = self._resolve(pick, r) if not pick.clear else None
        except ValueError:  # a malformed ray from a client
            xy = None
        info = point = None
        if xy is not None:
            x, y = xy
            if r.result is not None:
                info = viz.inspect_pixel(r.frame, r.result, x, y, r.gt)
            d = float(r.frame.depth[y, x])
            k = r.frame.intrinsics
            point = np.array([(x - k.cx) / k.fx * d, (y - k.cy) / k.fy * d, d]) if d > 0 else None
        self.picks = (self.picks + [xy])[-50:]
        with self.atomic():
            self.publisher.publish_pick(r, pick, xy, info, point)

    def resolve(
        self, origin: Any, direction: Any, on_image: bool = False
    ) -> tuple[int, int] | None:
        """Click ray -> pixel ``(x, y)`` of the view on screen (any thread), None if missed."""
        r = self.rendered
        if r is None:
            return None
        try:
            return self._resolve(_Ray(tuple(origin), tuple(direction), on_image), r)
        except ValueError:
            return None

    def _resolve(self, pick: Any, r: Rendered) -> tuple[int, int] | None:
        """Click ray -> pixel: a visible 2-D layer plane first, else the nearest cloud point."""
        scene = getattr(self.publisher, "scene", None)
        plane, cloud = getattr(scene, "plane", None), getattr(scene, "cloud", None)
        xy = None
        if plane is not None and any(v for _, v, _ in r.view.layers):
            xy = viz.image_pixel(plane, pick.origin, pick.direction)
        if xy is None and not pick.on_image and cloud is not None:
            k = viz.pick_point(cloud, pick.origin, pick.direction)
            if k >= 0:
                xy = (k % r.frame.shape[1], k // r.frame.shape[1])
        return xy

    def _report_crash(self, exc: BaseException) -> None:
        line = f"internal error: {type(exc).__name__}: {exc}"
        self.errors.append(line)
        traceback.print_exc(file=sys.stderr)
        with self._cond:  # do not leave waiters hanging
            self._done_version = max(self._done_version, self.state.version)
            self._cond.notify_all()
