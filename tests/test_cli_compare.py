"""``wastseg eval --compare A.toml B.toml REC``: the regression gate, run as a subprocess."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from wastseg.params import Params

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wastseg", *args], capture_output=True, text=True, cwd=ROOT
    )


@pytest.fixture(scope="module")
def presets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    d = tmp_path_factory.mktemp("presets")
    good = Params.preset("default").save(d / "a.toml")
    same = Params.preset("default").save(d / "a2.toml")
    # every object is smaller than 20000 px, raised parts and depth-less objects are not
    # kept: the foreground's local masks are all dropped
    broken = {
        "background.min_area_px": 20000,
        "background.min_raised_area_px": 0,
        "background.depthless_min_px": 0,
    }
    bad = Params.preset("default").update(broken).save(d / "bad.toml")
    return Path(good), Path(same), Path(bad)


def _rows(stdout: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip("|").split("|")]
        for line in stdout.splitlines()
        if re.match(r"^\| \d+ \|", line)
    ]


def test_identical_presets_pass(small_recording: Path, presets, tmp_path: Path) -> None:
    a, same, _ = presets
    out = tmp_path / "cmp.json"
    r = run("eval", "--compare", str(a), str(same), str(small_recording), "--json", str(out))
    assert r.returncode == 0, r.stderr
    rows = _rows(r.stdout)
    assert len(rows) == 4  # the four scene frames of the fixture, belt frames left out
    assert all(row[4] == "+0.000" and row[7] == "+0.000" for row in rows)
    assert "ok: B is not worse" in r.stdout
    doc = json.loads(out.read_text())
    assert doc["regressed"] is False
    assert doc["mean"]["paper_clipped"][0] == doc["mean"]["paper_clipped"][1] > 0.5
    # the same scores on every frame: the paired interval of the change is the point 0
    assert doc["delta_ci"]["paper_clipped_objects"] == [0.0, 0.0]
    assert "dP +0.000 [+0.000, +0.000]" in r.stdout


def test_bad_preset_fails_with_deltas(small_recording: Path, presets) -> None:
    a, _, bad = presets
    r = run("eval", "--compare", str(a), str(bad), str(small_recording))
    assert r.returncode == 1, r.stderr
    rows = _rows(r.stdout)
    assert len(rows) == 4
    dps = [float(row[4]) for row in rows]
    assert all(dp < -0.5 for dp in dps)
    worst = [min(float(row[4]), float(row[7])) for row in rows]
    assert worst == sorted(worst)  # worst frame first
    assert "REGRESSION" in r.stdout
    assert re.search(r"mean clipped P: A 0\.\d+  B 0\.000  dP -0\.\d+", r.stdout)
    # every frame loses more than 0.5: the whole interval of the change lies below -0.5
    m = re.search(r"dP -0\.\d+ \[(-0\.\d+), (-0\.\d+)\]", r.stdout)
    assert m and float(m[1]) <= float(m[2]) < -0.5


def test_tolerance_lets_a_regression_through(small_recording: Path, presets) -> None:
    a, _, bad = presets
    r = run("eval", "--compare", str(a), str(bad), str(small_recording), "--tolerance", "1.0")
    assert r.returncode == 0, r.stderr
    assert "ok: B is not worse" in r.stdout


def test_compare_refuses_params_option(small_recording: Path, presets) -> None:
    a, same, _ = presets
    r = run("eval", "--compare", str(a), str(same), str(small_recording), "--preset", "paper")
    assert r.returncode == 2
    assert "wastseg: error: --compare A.toml B.toml takes no --pred, --params" in r.stderr


def test_compare_rejects_negative_tolerance(small_recording: Path, presets) -> None:
    a, same, _ = presets
    r = run("eval", "--compare", str(a), str(same), str(small_recording), "--tolerance", "-1")
    assert r.returncode == 2
    assert "--tolerance must be >= 0, got -1.0" in r.stderr
