"""``wastseg.tune`` and ``wastseg tune``: Optuna search against ground truth, shared storage."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest

from wastseg.background import fit_gmm
from wastseg.errors import ParamsError, WastsegError
from wastseg.io import open_recording
from wastseg.params import Params
from wastseg.tune import (
    DEFAULT_SPACE,
    FIXED_KEYS,
    clipped_paper_p,
    open_storage,
    search_space,
    suggest,
    tune,
    write_outputs,
)

ROOT = Path(__file__).resolve().parents[1]
#: Edges that never fire: touching objects merge (clipped P 0.40 on the fixture, 0.82 default).
BAD = {"edges.step_mm": 200.0, "edges.step_low_mm": 200.0, "edges.normal_edges": False}
SPACE = ("edges.step_mm", "edges.step_low_mm", "edges.normal_edges", "ambiguous.score_threshold")


@pytest.fixture(scope="module")
def labeled(small_recording: Path):
    with open_recording(small_recording) as rec:
        belt = rec.belt_indices()
        model = fit_gmm((rec[i] for i in belt), Params().background)
        items = [(rec[i], rec.ground_truth(i)) for i in range(len(rec)) if i not in set(belt)]
    return items, model


def test_tuning_a_bad_preset_improves_clearly(labeled, tmp_path: Path) -> None:
    items, model = labeled
    bad = Params().update(BAD)
    res = tune(items, model, bad, trials=12, space=SPACE, seed=0)
    assert res.start_value == pytest.approx(clipped_paper_p(items, model, bad), abs=1e-12)
    assert res.start_value < 0.5
    assert res.best_value > res.start_value + 0.25
    # the best preset really scores what the study recorded
    assert clipped_paper_p(items, model, res.best_params) == pytest.approx(res.best_value)
    assert res.study.trials[0].params == {k: bad.get(k) for k in SPACE}  # start enqueued first
    # same seed, same study
    again = tune(items, model, bad, trials=12, space=SPACE, seed=0)
    assert again.best_value == res.best_value
    paths = write_outputs(res, tmp_path / "out")
    assert Params.load(paths["best.toml"]) == res.best_params
    rows = list(csv.DictReader(paths["trials.csv"].open()))
    assert [int(r["number"]) for r in rows] == list(range(12))
    assert max(float(r["value"]) for r in rows) == pytest.approx(res.best_value)
    imp = json.loads(paths["importances.json"].read_text())
    assert set(imp) <= set(SPACE) and imp
    doc = json.loads(paths["trials.json"].read_text())
    assert doc["summary"]["best_value"] == res.best_value and len(doc["trials"]) == 12


def test_a_foreground_key_is_searched_with_the_model_kept(labeled) -> None:
    """A minimum area that drops every object (and no exception for raised ones): the study
    finds a small one again, on the study's model as it is (the foreground's own keys need no
    refit)."""
    items, model = labeled
    bad = Params().update({"background.min_area_px": 20_000, "background.min_raised_area_px": 0})
    res = tune(items, model, bad, trials=8, space=["background.min_area_px"], seed=0)
    assert res.start_value < 0.05  # all but a trace dropped
    assert res.best_params.background.min_area_px < 1000
    assert res.best_value > 0.5
    assert clipped_paper_p(items, model, res.best_params) == pytest.approx(res.best_value)


def test_every_suggestion_is_a_valid_params(labeled) -> None:
    specs = search_space([s.key for s in Params.specs() if s.key not in FIXED_KEYS])  # all
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    for _ in range(30):
        trial = study.ask()
        values = {s.key: suggest(trial, s) for s in specs}
        p = Params().update(values)  # raises ParamsError when out of range
        for s in specs:
            if s.min is not None:
                assert s.min <= p.get(s.key) <= s.max
        study.tell(trial, 0.0)


def test_wide_integer_ranges_are_searched_on_a_log_scale() -> None:
    """A pixel area from 1 to 1 000 000 px: uniform draws would sit at ~500 000; log-uniform
    ones at ~1000, and a tenth of them below 4 (the bottom decades are searched too)."""
    wide = next(s for s in Params.specs() if s.key == "refine.join_min_px")
    from_zero = next(s for s in Params.specs() if s.key == "background.min_area_px")
    narrow = next(s for s in Params.specs() if s.key == "ambiguous.max_expansions")
    assert (wide.min, wide.max) == (1, 1_000_000) and from_zero.min == 0
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    draws: dict[str, list] = {"wide": [], "zero": [], "narrow": []}
    for _ in range(400):
        trial = study.ask()
        draws["wide"].append(suggest(trial, wide))
        draws["zero"].append(suggest(trial, from_zero))
        draws["narrow"].append(suggest(trial, narrow))
        study.tell(trial, 0.0)
    assert 300 < np.median(draws["wide"]) < 3000
    assert np.quantile(draws["wide"], 0.1) < 10
    assert min(draws["zero"]) >= 1 and np.median(draws["zero"]) < 1000  # 0 ("off") not tried
    lo, hi = narrow.min, narrow.max  # a short range stays uniform, ends included
    assert hi < 100 and set(draws["narrow"]) == set(range(int(lo), int(hi) + 1))


def test_search_space_errors() -> None:
    assert [s.key for s in search_space()] == list(DEFAULT_SPACE)
    with pytest.raises(ParamsError, match=r"unknown parameter 'relabel\.nope'"):
        search_space(["relabel.nope"])
    # what the model is fitted with stays fixed; the foreground's own background keys do not
    for key in ("background.n_mixtures", "background.min_sigma_mm", "background.mode"):
        with pytest.raises(ParamsError, match=rf"'{key}' changes the background model"):
            search_space([key])
    assert [s.key for s in search_space(["background.min_area_px"])] == ["background.min_area_px"]
    with pytest.raises(ParamsError, match=r"'relabel\.w_lab' given twice"):
        search_space(["relabel.w_lab", "relabel.w_lab"])
    with pytest.raises(ParamsError, match="no parameter to search"):
        search_space([])


def test_tune_argument_errors(labeled) -> None:
    items, model = labeled
    with pytest.raises(ValueError, match="no labeled frame"):
        tune([], model, Params(), trials=1)
    with pytest.raises(ValueError, match=r"`trials` must be >= 1, got 0"):
        tune(items, model, Params(), trials=0)
    with pytest.raises(WastsegError, match=r"storage 'study\.db': give an RDB URL"):
        open_storage("study.db")


def test_journal_storage_accumulates_one_study(labeled, tmp_path: Path) -> None:
    items, model = labeled
    journal = str(tmp_path / "study.log")
    tune(items[:1], model, Params(), trials=2, space=["relabel.w_xy"], storage=journal, seed=1)
    res = tune(
        items[:1], model, Params(), trials=2, space=["relabel.w_xy"], storage=journal, seed=2
    )
    assert res.n_trials == 4
    assert [t.number for t in res.study.trials] == [0, 1, 2, 3]


def test_two_processes_share_one_sqlite_study(small_recording: Path, tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    cmd = [sys.executable, "-m", "wastseg", "tune", str(small_recording), "--trials", "3"]
    cmd += ["--storage", url, "--study", "s1", "--frames", "1", "--space", "relabel.w_xy"]
    procs = [
        subprocess.Popen(
            [*cmd, "--seed", str(k), "--out", str(tmp_path / f"out{k}")],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in (1, 2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert "trial " in out and "best P clipped" in out
    study = optuna.load_study(study_name="s1", storage=url)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 6
    assert sorted(t.number for t in done) == list(range(6))
    assert (tmp_path / "out2" / "best.toml").exists()


def test_cli_tune_errors(small_recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    base = [sys.executable, "-m", "wastseg", "tune", str(small_recording), "--out", str(out)]
    r = subprocess.run([*base, "--trials", "0"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "--trials must be >= 1, got 0" in r.stderr
    r = subprocess.run(
        [*base, "--trials", "1", "--space", "slic.bogus"], capture_output=True, text=True, cwd=ROOT
    )
    assert r.returncode == 2 and "unknown parameter 'slic.bogus'" in r.stderr
    # told before the recording is read: nothing printed, no output folder made
    assert r.stdout == "" and not out.exists()
