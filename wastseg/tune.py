"""Parameter search against ground truth with Optuna (DESIGN §12).

The objective of a trial is the paper's clipped metric — the mean over every ground-truth object
of ``clip(P_i, 0, 1)`` (DESIGN §8) — over a fixed set of labeled frames. Each frame keeps its own
:class:`~wastseg.cache.StageCache`, so a trial that only changes, say, a relabel weight re-runs
only the relabel stage and those after it.

The study lives in an Optuna storage: an RDB URL (``sqlite:///study.db``, ``postgresql://...``)
or a journal file (a path ending in ``.log`` or ``.journal``), so several processes or machines
that open the same study name on the same storage add trials to one study.

Example (CLI): ``wastseg tune REC.mcap --trials 50 --out tune/`` then, on other machines,
``wastseg tune REC.mcap --trials 50 --storage sqlite:////shared/tune/study.db``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import optuna

from wastseg.background import FIT_FIELDS
from wastseg.cache import StageCache
from wastseg.errors import ParamsError, WastsegError
from wastseg.metrics import evaluate_frame
from wastseg.params import FieldSpec, Params
from wastseg.pipeline import run as run_pipeline
from wastseg.types import Frame, GroundTruth

#: Parameters searched when no space is given: the stages after the foreground, which a
#: per-frame cache makes cheap to re-run (the background model is fixed during a study).
DEFAULT_SPACE: Final[tuple[str, ...]] = (
    "slic.px_per_superpixel",
    "slic.compactness",
    "edges.step_mm",
    "edges.step_low_mm",
    "edges.normal_edges",
    "edges.normal_angle_deg",
    "ambiguous.max_expansions",
    "ambiguous.min_part_superpixels",
    "ambiguous.score_threshold",
    "relabel.w_lab",
    "relabel.w_depth",
    "relabel.w_xy",
    "relabel.new_body_px",
)

#: An integer range whose top is at least this many times its bottom is searched on a log
#: scale (:func:`suggest`).
LOG_RATIO: Final = 100

#: Tries to open an RDB storage whose schema another process may be creating.
_STORAGE_ATTEMPTS: Final = 5

#: Keys that would need the background model fitted again (or another kind of model); not
#: searchable here. The other background keys act on each frame's foreground with the study's
#: model as it is, and are searchable.
FIXED_KEYS: Final = frozenset({"background.mode", *(f"background.{name}" for name in FIT_FIELDS)})


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    best_params : Params
        The start params with the best trial's values applied.
    best_value, start_value : float
        Mean clipped paper P of the best trial and of the start params (in [0, 1]).
    n_trials : int
        Completed trials in the study (all processes), this run's included.
    study : optuna.Study
    space : tuple of FieldSpec
    """

    best_params: Params
    best_value: float
    start_value: float
    n_trials: int
    study: optuna.Study
    space: tuple[FieldSpec, ...]


def parse_space(text: str | None) -> list[str] | None:
    """Comma-separated keys as a user types them (``"a.b, c.d"``), checked by
    :func:`search_space`; None for no text (the default space).

    Raises
    ------
    ParamsError
        As :func:`search_space`.
    """
    keys = [k.strip() for k in (text or "").split(",") if k.strip()] or None
    if keys is not None:
        search_space(keys)
    return keys


def search_space(keys: Sequence[str] | None = None) -> tuple[FieldSpec, ...]:
    """The :class:`~wastseg.params.FieldSpec` of each key to search.

    Parameters
    ----------
    keys : sequence of str, optional
        Dotted keys (``"relabel.w_lab"``); default :data:`DEFAULT_SPACE`.

    Raises
    ------
    ParamsError
        If a key is unknown, repeated, or one the background model is fitted with
        (:data:`FIXED_KEYS`: the model is fixed during a study).
    """
    keys = DEFAULT_SPACE if keys is None else tuple(keys)
    by_key = {s.key: s for s in Params.specs()}
    out = []
    for k in keys:
        if k not in by_key:
            raise ParamsError(f"search space: unknown parameter {k!r}")
        if k in FIXED_KEYS:
            raise ParamsError(
                f"search space: {k!r} changes the background model, which a study keeps fixed "
                "(the foreground's own background keys, e.g. background.min_area_px, can be "
                "searched)"
            )
        if by_key[k] in out:
            raise ParamsError(f"search space: {k!r} given twice")
        out.append(by_key[k])
    if not out:
        raise ParamsError("search space: no parameter to search")
    return tuple(out)


def suggest(trial: optuna.Trial, spec: FieldSpec) -> Any:
    """Ask ``trial`` for a value of one parameter inside its declared range.

    An integer range that spans :data:`LOG_RATIO` or more (a pixel area from 1 to 100 000, a
    count) is searched on a log scale, from 1 when it starts at 0 (0, "off", is then not
    tried): uniform sampling would spend nearly every trial on its top decade."""
    if spec.choices is not None:
        return trial.suggest_categorical(spec.key, list(spec.choices))
    if spec.type is bool:
        return trial.suggest_categorical(spec.key, [False, True])
    if spec.type is int:
        step = max(int(spec.step or 1), 1)
        low = max(int(spec.min), 1)
        if step == 1 and int(spec.max) >= LOG_RATIO * low:
            return trial.suggest_int(spec.key, low, int(spec.max), log=True)
        hi = int(spec.min + (int(spec.max) - int(spec.min)) // step * step)
        return trial.suggest_int(spec.key, int(spec.min), hi, step=step)
    step = float(spec.step) if spec.step else None
    hi = float(spec.max)
    if step:  # Optuna wants max - min to be a multiple of the step
        hi = float(spec.min) + math.floor((hi - spec.min) / step + 1e-9) * step
        hi = round(hi, 10)
    return trial.suggest_float(spec.key, float(spec.min), hi, step=step)


def clipped_paper_p(
    items: Sequence[tuple[Frame, GroundTruth]],
    model: Any,
    params: Params,
    caches: Sequence[StageCache] | None = None,
) -> float:
    """Mean of ``clip(P_i, 0, 1)`` over every ground-truth object of ``items``.

    Parameters
    ----------
    items : sequence of (Frame, GroundTruth)
        Labeled scene frames.
    model : GmmModel, PlaneModel or None
        Background model, as :func:`wastseg.pipeline.run` takes it.
    params : Params
    caches : sequence of StageCache, optional
        One per item, reused across calls.

    Returns
    -------
    float
        In [0, 1]; 0 when the frames hold no ground-truth object.
    """
    total, n = 0.0, 0
    for k, (frame, gt) in enumerate(items):
        result = run_pipeline(frame, model, params, caches[k] if caches is not None else None)
        m = evaluate_frame(result.labels, gt.labels)
        p = np.array([o.p_paper for o in m.objects], float)
        total += float(np.clip(p, 0.0, 1.0).sum())
        n += p.size
    return total / n if n else 0.0


def open_storage(url: str) -> optuna.storages.BaseStorage | str:
    """An Optuna storage for ``url``: a journal file for ``*.log``/``*.journal``, else an RDB URL.

    Raises
    ------
    WastsegError
        If ``url`` is neither an RDB URL (``dialect://...``) nor a journal file path.
    """
    if url.endswith((".log", ".journal")) and "://" not in url:
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        return JournalStorage(JournalFileBackend(url))
    if "://" not in url:
        raise WastsegError(
            f"storage {url!r}: give an RDB URL (sqlite:///study.db) or a journal file (*.log)"
        )
    from sqlalchemy.exc import IntegrityError, OperationalError

    kwargs = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    for attempt in range(_STORAGE_ATTEMPTS):
        try:
            return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
        except (IntegrityError, OperationalError):
            # another process is creating the same new database's schema right now
            if attempt == _STORAGE_ATTEMPTS - 1:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def tune(
    items: Sequence[tuple[Frame, GroundTruth]],
    model: Any,
    start: Params,
    *,
    trials: int,
    space: Sequence[str] | None = None,
    storage: str | None = None,
    study_name: str = "wastseg",
    seed: int = 0,
    callback: Callable[[optuna.trial.FrozenTrial, float], None] | None = None,
) -> TuneResult:
    """Search parameters that maximise the clipped paper P on ``items``.

    Parameters
    ----------
    items : sequence of (Frame, GroundTruth)
        Labeled scene frames (decoded once; kept in memory for the whole study).
    model : GmmModel, PlaneModel or None
        Background model, fixed for the study.
    start : Params
        Start point: enqueued as the first trial of a new study, and the base that the
        searched values are applied to.
    trials : int
        Trials this call runs (other processes on the same storage add their own).
    space : sequence of str, optional
        Dotted keys to search; default :data:`DEFAULT_SPACE`.
    storage : str, optional
        RDB URL or journal file (:func:`open_storage`); default: in memory.
    study_name : str
        Study to create or join.
    seed : int
        Seed of the TPE sampler (give each concurrent worker its own).
    callback : callable, optional
        Called after every trial of this call with the trial and the best value so far.

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError
        If ``items`` is empty or ``trials < 1``.
    ParamsError
        From :func:`search_space`.
    """
    if not items:
        raise ValueError("no labeled frame to tune on")
    if trials < 1:
        raise ValueError(f"`trials` must be >= 1, got {trials}")
    specs = search_space(space)
    caches = [StageCache(max_entries=256) for _ in items]
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(trials // 2, 2)))
    study = optuna.create_study(
        study_name=study_name,
        storage=open_storage(storage) if storage else None,
        direction="maximize",
        sampler=sampler,
        load_if_exists=True,
    )
    start_values = {s.key: start.get(s.key) for s in specs}
    if not study.trials:
        study.enqueue_trial(start_values, skip_if_exists=True)

    def objective(trial: optuna.Trial) -> float:
        p = start.update({s.key: suggest(trial, s) for s in specs})
        return clipped_paper_p(items, model, p, caches)

    def on_trial(st: optuna.Study, tr: optuna.trial.FrozenTrial) -> None:
        if callback is not None:
            callback(tr, st.best_value)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study.optimize(objective, n_trials=trials, callbacks=[on_trial])
    best = study.best_trial
    best_params = start.update({k: v for k, v in best.params.items() if k in start_values})
    start_value = clipped_paper_p(items, model, start, caches)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    return TuneResult(best_params, float(best.value), start_value, len(done), study, specs)


def importances(study: optuna.Study) -> dict[str, float]:
    """Parameter importances (:mod:`optuna.importance`, PED-ANOVA); empty when undefined.

    PED-ANOVA needs no scikit-learn (Optuna's default fANOVA does). Undefined with fewer than
    two completed trials or when every trial scored the same.
    """
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(done) < 2 or len({t.value for t in done}) < 2:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        try:
            imp = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
            )
        except (RuntimeError, ValueError):
            return {}
    return {k: float(v) for k, v in imp.items()}


def trial_rows(study: optuna.Study) -> list[dict[str, Any]]:
    """One dict per trial: number, state, value, duration_s and every parameter."""
    rows = []
    for t in study.trials:
        dur = t.duration.total_seconds() if t.duration is not None else None
        row: dict[str, Any] = {
            "number": t.number,
            "state": t.state.name,
            "value": t.value,
            "duration_s": dur,
        }
        row.update(t.params)
        rows.append(row)
    return rows


def write_outputs(result: TuneResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``best.toml``, ``importances.json``, ``trials.csv`` and ``trials.json``.

    Each file is written to a temporary name and renamed. Returns the paths by name.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(result.study)
    fields = ["number", "state", "value", "duration_s"] + [s.key for s in result.space]
    fields += sorted({k for r in rows for k in r} - set(fields))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    summary = {
        "best_value": result.best_value,
        "start_value": result.start_value,
        "n_trials": result.n_trials,
        "best_trial": result.study.best_trial.number,
        "best_params": result.study.best_trial.params,
    }
    texts = {
        "best.toml": result.best_params.to_toml(),
        "importances.json": json.dumps(importances(result.study), indent=1),
        "trials.csv": buf.getvalue(),
        "trials.json": json.dumps({"summary": summary, "trials": rows}, indent=1),
    }
    paths = {}
    for name, text in texts.items():
        p = out / name
        tmp = out / f".{name}.tmp"
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
        paths[name] = p
    return paths
