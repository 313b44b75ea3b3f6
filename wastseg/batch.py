"""Segment (and evaluate) many recordings: a local process pool or a Dask cluster (DESIGN §12).

One recording is one task, :func:`process_recording`, a pure function of its inputs that writes
its results atomically and skips what is already complete:

- ``DIR/<name>/`` — the dataset (:func:`wastseg.io.dataset.write_dataset`, temp folder +
  rename), complete when ``manifest.json`` exists;
- ``DIR/<name>.eval.json`` — the recording's scores against its own ground truth, computed
  from the written dataset (temp file + rename), only when the recording has ground truth.

So a task that runs twice (a rerun, or a retry after a worker was lost mid-write) neither loses
nor duplicates a result, and the local pool and a Dask cluster give identical files (up to the
``created`` time stamps the dataset format records).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from wastseg.belt import resolve_background, scene_indices
from wastseg.errors import WastsegError
from wastseg.evaluate import FrameResult, summarize_evaluation
from wastseg.io import open_recording
from wastseg.io.dataset import DatasetFrame, SourceInfo, object_records, read_dataset, write_dataset
from wastseg.metrics import evaluate_frame
from wastseg.params import Params
from wastseg.pipeline import run as run_pipeline

#: Name of the dataset manifest; its presence marks a complete dataset folder.
MANIFEST = "manifest.json"

#: glibc ``mallopt`` parameters and the values :func:`_relax_malloc` sets (bytes).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_BYTES, _MMAP_BYTES = 64 << 20, 32 << 20
_malloc_relaxed = False


def _relax_malloc() -> None:
    """Undo the Dask nanny's ``MALLOC_TRIM_THRESHOLD_=65536`` inside a worker (glibc only).

    With that variable glibc stops adapting its mmap threshold, so every frame-sized array
    (a 640x480 float32 is 1.2 MB) is mmapped, page-faulted and unmapped again: the pipeline ran
    1.8x slower in a Dask worker (docs/benchmarks.md, Batch). Raising both thresholds with
    ``mallopt`` restores the single-process speed. A no-op elsewhere.
    """
    global _malloc_relaxed
    if _malloc_relaxed or "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        return
    _malloc_relaxed = True
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_BYTES)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES)
    except (OSError, AttributeError):  # not glibc: nothing to undo
        pass


@dataclass(frozen=True)
class Segmented:
    """What :func:`segment_recording` wrote.

    Attributes
    ----------
    out_dir : Path
        The dataset folder.
    n_frames, n_objects : int
        Frames written and objects in them.
    background : str
        Where the belt model came from.
    """

    out_dir: Path
    n_frames: int
    n_objects: int
    background: str


@dataclass(frozen=True)
class Job:
    """One recording of a batch; plain data, so it pickles to any worker.

    ``params`` is the preset as a dict (:meth:`Params.to_dict`); ``topics`` maps ``color``,
    ``depth`` and ``calibration`` to a topic override or None.
    """

    recording: str
    out_dir: str
    params: dict[str, dict[str, Any]]
    background: str | None = None
    topics: tuple[tuple[str, str | None], ...] = ()


@dataclass(frozen=True)
class Outcome:
    """Result of one :class:`Job`.

    Attributes
    ----------
    name : str
        The output name (recording file stem).
    recording, out_dir : str
    segmented, evaluated : bool
        Whether this run did that step (False: it was already complete, or there is no
        ground truth to evaluate against).
    n_frames, n_objects : int
        Of the dataset (read back when it was already complete).
    scores : dict or None
        ``{"paper_clipped", "paper_raw", "overlap_f", "boundary_f", "n_frames"}`` over all
        scene kinds, and ``"paper_clipped_ci"``, ``"paper_raw_ci"``: their 95 % bootstrap
        intervals ``[low, high]`` over frames; None without ground truth.
    seconds : float
        Wall time of the task.
    """

    name: str
    recording: str
    out_dir: str
    segmented: bool
    evaluated: bool
    n_frames: int
    n_objects: int
    scores: dict[str, float] | None
    seconds: float


def segment_recording(
    recording: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    params: Params,
    *,
    background: str | None = None,
    save_background: str | None = None,
    topics: dict[str, str | None] | None = None,
    overwrite: Literal["backup", "error"] = "backup",
    progress: Callable[[int, int], None] | None = None,
) -> Segmented:
    """Run the pipeline on every scene frame of a recording and write a dataset folder.

    Parameters
    ----------
    recording : path
        MCAP recording.
    out_dir : path
        Dataset folder to write (atomically, :func:`~wastseg.io.dataset.write_dataset`).
    params : Params
    background : str, optional
        ``--background`` of ``wastseg segment``: an empty-belt ``.mcap``, a ``.npz`` model, or
        ``"plane"``; default: the recording's own belt-only frames (which are not segmented).
    save_background : str, optional
        Save the learned belt model here (``.npz``).
    topics : dict, optional
        ``color``/``depth``/``calibration`` topic overrides.
    overwrite : {"backup", "error"}
        What to do with an existing dataset at ``out_dir``.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame.

    Returns
    -------
    Segmented

    Raises
    ------
    WastsegError
        No belt model can be learned, or the recording has only belt frames; and what
        opening the recording or writing the dataset raises.
    """
    topics = dict(topics or {})
    with open_recording(
        recording,
        color_topic=topics.get("color"),
        depth_topic=topics.get("depth"),
        calibration_topic=topics.get("calibration"),
    ) as rec:
        bg = resolve_background(rec, background, params, save_to=save_background)
        indices = scene_indices(rec, bg)
        kinds = rec.scene_kinds if rec.has_ground_truth else None
        frames = []
        for n, i in enumerate(indices, 1):
            frame = rec[i]
            result = run_pipeline(frame, bg.model, bg.params)
            labels = result.labels.astype("uint16")
            classes = {int(o.id): o.class_name for o in result.objects}
            records = object_records(labels, classes, frame.depth, frame.intrinsics)
            frames.append(
                DatasetFrame(
                    index=i,
                    log_time_ns=int(rec.timestamps_ns[i]),
                    labels=labels,
                    classes=classes,
                    scene_kind=kinds[i] if kinds else None,
                    objects=tuple(records),
                )
            )
            if progress is not None:
                progress(n, len(indices))
        info = rec.info
        names = {"color": info.color_topic, "depth": info.depth_topic}
        if info.calibration_topic:
            names["calibration"] = info.calibration_topic
        source = SourceInfo.from_file(rec.path, names)
    if not frames:
        raise WastsegError(f"{recording}: no scene frames to segment (only belt frames)")
    out = write_dataset(
        out_dir, frames, source=source, params=bg.params.to_dict(), overwrite=overwrite
    )
    n_obj = sum(int(f.labels.max()) for f in frames)
    return Segmented(Path(out), len(frames), n_obj, bg.source)


def is_complete(out_dir: str | os.PathLike[str]) -> bool:
    """Whether ``out_dir`` holds a dataset that :func:`write_dataset` finished."""
    return (Path(out_dir) / MANIFEST).is_file()


def evaluate_dataset(
    recording: str | os.PathLike[str],
    dataset_dir: str | os.PathLike[str],
    topics: dict[str, str | None] | None = None,
) -> dict[str, Any] | None:
    """Score a written dataset against its recording's ground truth.

    Returns
    -------
    dict or None
        :meth:`Evaluation.to_dict` of method ``"wastseg"``; None when the recording has no
        ground truth or none of the dataset's frames has any.
    """
    topics = dict(topics or {})
    ds = read_dataset(dataset_dir)
    rows = []
    with open_recording(
        recording,
        color_topic=topics.get("color"),
        depth_topic=topics.get("depth"),
        calibration_topic=topics.get("calibration"),
    ) as rec:
        if not rec.has_ground_truth:
            return None
        for f in ds.frames:
            gt = rec.ground_truth(f.index)
            if gt is None or gt.scene_kind == "belt":
                continue
            m = evaluate_frame(f.labels, gt.labels)
            rows.append(FrameResult(f.index, f.log_time_ns, gt.scene_kind, "wastseg", m))
    if not rows:
        return None
    return summarize_evaluation(("wastseg",), rows).to_dict()


def process_recording(job: Job) -> Outcome:
    """Segment one recording and evaluate it, skipping whatever is already complete.

    Safe to run more than once, also concurrently with a lost attempt's leftovers: each output
    appears by one atomic rename.
    """
    _relax_malloc()
    t0 = time.perf_counter()
    out = Path(job.out_dir)
    topics = dict(job.topics)
    segmented = False
    if not is_complete(out):
        segment_recording(
            job.recording,
            out,
            Params.from_dict(job.params),
            background=job.background,
            topics=topics,
        )
        segmented = True
    eval_path = out.with_name(out.name + ".eval.json")
    evaluated = False
    if eval_path.is_file():
        doc = json.loads(eval_path.read_text(encoding="utf-8"))
    else:
        doc = evaluate_dataset(job.recording, out, topics)
        if doc is not None:
            tmp = eval_path.with_name(f".{eval_path.name}.tmp-{os.getpid()}")
            tmp.write_text(json.dumps(doc, indent=1, sort_keys=True), encoding="utf-8")
            tmp.replace(eval_path)
            evaluated = True
    ds = read_dataset(out)
    n_obj = sum(int(f.labels.max()) for f in ds.frames)
    scores = None
    if doc is not None:
        s = doc["table"]["wastseg"]["all"]
        scores = {
            "paper_clipped": s["paper_clipped_objects"],
            "paper_raw": s["paper_raw_objects"],
            "paper_clipped_ci": s["ci"]["paper_clipped_objects"],
            "paper_raw_ci": s["ci"]["paper_raw_objects"],
            "overlap_f": s["overlap_f"],
            "boundary_f": s["boundary_f"],
            "n_frames": s["n_frames"],
        }
    return Outcome(
        out.name,
        str(job.recording),
        str(out),
        segmented,
        evaluated,
        len(ds.frames),
        n_obj,
        scores,
        time.perf_counter() - t0,
    )


def make_jobs(
    recordings: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    params: Params,
    *,
    background: str | None = None,
    topics: dict[str, str | None] | None = None,
) -> list[Job]:
    """One :class:`Job` per recording, writing ``out_dir/<file stem>/``.

    Raises
    ------
    WastsegError
        No recording, a recording that does not exist, or two with the same file stem.
    """
    if not recordings:
        raise WastsegError("batch: no recording given")
    seen: dict[str, str] = {}
    jobs = []
    for r in recordings:
        p = Path(r)
        if not p.is_file():
            raise WastsegError(f"{p}: no such recording")
        if p.stem in seen:
            raise WastsegError(f"{p}: same output name {p.stem!r} as {seen[p.stem]}")
        seen[p.stem] = str(p)
        jobs.append(
            Job(
                str(p.resolve()),
                str(Path(out_dir).resolve() / p.stem),
                params.to_dict(),
                background,
                tuple(sorted((topics or {}).items())),
            )
        )
    return jobs


def run_local(jobs: Sequence[Job], workers: int) -> Iterator[Outcome]:
    """Run ``jobs`` on a process pool of ``workers`` (in this process when 1); yield as done."""
    if workers < 1:
        raise ValueError(f"`workers` must be >= 1, got {workers}")
    if workers == 1:
        for job in jobs:
            yield process_recording(job)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        futures = [pool.submit(process_recording, job) for job in jobs]
        for fut in as_completed(futures):
            yield fut.result()


def run_dask(jobs: Sequence[Job], scheduler: Any, *, retries: int = 2) -> Iterator[Outcome]:
    """Run ``jobs`` on a Dask distributed cluster; yield outcomes as they finish.

    Parameters
    ----------
    jobs : sequence of Job
    scheduler : str or distributed.Client
        Scheduler address (``tcp://host:8786``) or a connected client.
    retries : int
        Extra attempts of a task that raised. A task whose worker died is rescheduled by the
        scheduler itself (up to ``distributed.scheduler.allowed-failures`` times).
    """
    from distributed import Client
    from distributed import as_completed as dask_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = [
            client.submit(
                process_recording,
                job,
                key=f"wastseg-batch-{i}-{Path(job.out_dir).name}",
                retries=retries,
                pure=False,
            )
            for i, job in enumerate(jobs)
        ]
        for fut in dask_completed(futures):
            yield fut.result()
    finally:
        if client is not scheduler:
            client.close()


def summary(outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """JSON-ready summary of a batch, recordings sorted by name (so runs compare equal)."""
    rows = sorted(outcomes, key=lambda o: o.name)
    return {
        "recordings": [
            {k: v for k, v in asdict(o).items() if k not in ("seconds", "segmented", "evaluated")}
            for o in rows
        ]
    }
