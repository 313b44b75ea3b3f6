"""``wastseg.batch`` and ``wastseg batch``: a process pool and a real Dask ``LocalCluster``."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from wastseg.batch import Job, is_complete, make_jobs, process_recording, run_dask, run_local
from wastseg.errors import WastsegError
from wastseg.io.dataset import read_dataset
from wastseg.params import Params

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("a", "b", "c", "d")


@pytest.fixture(scope="module")
def recordings(small_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("recs")
    out = []
    for name in NAMES:
        shutil.copyfile(small_recording, d / f"{name}.mcap")
        out.append(d / f"{name}.mcap")
    return out


@pytest.fixture(scope="module")
def local_out(recordings, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("local")
    outcomes = list(run_local(make_jobs(recordings, out, Params()), workers=2))
    return out, outcomes


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as c,
    ):
        yield c


def _same_outputs(a: Path, b: Path) -> None:
    for name in NAMES:
        da, db = read_dataset(a / name), read_dataset(b / name)
        assert [f.index for f in da.frames] == [f.index for f in db.frames]
        for fa, fb in zip(da.frames, db.frames, strict=True):
            np.testing.assert_array_equal(fa.labels, fb.labels)
            assert fa.classes == fb.classes and fa.objects == fb.objects
            assert fa.scene_kind == fb.scene_kind and fa.log_time_ns == fb.log_time_ns
        ea = (a / f"{name}.eval.json").read_text()
        assert ea == (b / f"{name}.eval.json").read_text()


def _strip(outcomes) -> list[tuple]:
    return sorted((o.name, o.n_frames, o.n_objects, json.dumps(o.scores)) for o in outcomes)


def test_local_pool_segments_and_evaluates(local_out) -> None:
    out, outcomes = local_out
    assert sorted(o.name for o in outcomes) == list(NAMES)
    assert all(o.segmented and o.evaluated for o in outcomes)
    for o in outcomes:
        assert o.n_frames == 4  # the fixture's scenes; its 8 belt frames learn the model
        assert 0.5 < o.scores["paper_clipped"] <= 1.0
        lo, hi = o.scores["paper_clipped_ci"]  # its bootstrap interval over the frames
        assert lo <= o.scores["paper_clipped"] <= hi
        assert is_complete(out / o.name)
    # a rerun skips everything and changes nothing
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    jobs = [Job(o.recording, o.out_dir, Params().to_dict()) for o in outcomes]
    rerun = list(run_local(jobs, workers=1))
    assert not any(o.segmented or o.evaluated for o in rerun)
    assert _strip(rerun) == _strip(outcomes)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before


def test_dask_cluster_gives_the_local_outputs(recordings, local_out, client, tmp_path) -> None:
    out_local, outcomes_local = local_out
    outcomes = list(run_dask(make_jobs(recordings, tmp_path, Params()), client))
    assert _strip(outcomes) == _strip(outcomes_local)
    _same_outputs(out_local, tmp_path)


def test_lost_worker_still_does_every_recording_once(recordings, local_out, client, tmp_path):
    pids = client.run(os.getpid)
    killed: list[int] = []
    lost_keys: list[str] = []

    def kill_a_busy_worker() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                time.sleep(0.8)  # well inside the task (about 1.5 s a recording)
                lost_keys.extend(str(k) for k in client.processing()[busy[0]])
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed.append(pids[busy[0]])
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    outcomes = list(run_dask(make_jobs(recordings, tmp_path, Params()), client))
    killer.join()
    assert killed, "no worker was killed"
    client.wait_for_workers(2, timeout=60)
    assert killed[0] not in client.run(os.getpid).values()  # the nanny started a new one
    assert sorted(o.name for o in outcomes) == list(NAMES)  # each once
    # the task that was running on the killed worker ran again, from the start, elsewhere.
    # `processing()` also lists tasks queued on that worker, and one of those may have finished
    # (its dataset complete, so its rerun rightly skips it): require a redo, not one for each.
    lost = {k.rsplit("-", 1)[1] for k in lost_keys}
    assert lost and any(o.segmented for o in outcomes if o.name in lost)
    # no second write of a finished dataset (it would have been backed up as <name>.bak-*)
    assert not list(tmp_path.glob("*.bak-*"))
    _same_outputs(local_out[0], tmp_path)


def test_make_jobs_errors(recordings, tmp_path) -> None:
    with pytest.raises(WastsegError, match="batch: no recording given"):
        make_jobs([], tmp_path, Params())
    with pytest.raises(WastsegError, match=r"nope\.mcap: no such recording"):
        make_jobs([tmp_path / "nope.mcap"], tmp_path, Params())
    other = tmp_path / "sub"
    other.mkdir()
    shutil.copyfile(recordings[0], other / "a.mcap")
    with pytest.raises(WastsegError, match=r"a\.mcap: same output name 'a' as"):
        make_jobs([recordings[0], other / "a.mcap"], tmp_path, Params())
    with pytest.raises(ValueError, match=r"`workers` must be >= 1, got 0"):
        list(run_local(make_jobs(recordings[:1], tmp_path, Params()), workers=0))


def test_process_recording_reports_missing_belt(tmp_path) -> None:
    from wastseg.io.writer import write_recording
    from wastseg.synth import generate

    bare = tmp_path / "bare.mcap"
    write_recording(bare, [(f, None) for f, _ in generate(1, "simple", 3, belt_frames=0)])
    job = make_jobs([bare], tmp_path / "out", Params())[0]
    with pytest.raises(WastsegError, match="no belt-only frames to learn the belt from"):
        process_recording(job)
    assert not (tmp_path / "out" / "bare").exists()


def test_cli_batch_rerun_and_errors(recordings, local_out) -> None:
    out = local_out[0]
    cmd = [sys.executable, "-m", "wastseg", "batch", *map(str, recordings), "--out", str(out)]
    r = subprocess.run([*cmd, "--workers", "1"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "4 recordings (0 segmented, 4 already done)" in r.stdout
    # each line gives the clipped paper mean with its interval, as in the eval report
    assert re.search(
        r"frames, \d+ objects \(already done, P clipped [\d.]+ \[[\d.]+, [\d.]+\]\)", r.stdout
    )
    doc = json.loads((out / "batch.json").read_text())
    assert [x["name"] for x in doc["recordings"]] == list(NAMES)
    r = subprocess.run(
        [*cmd, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert "--workers is for the local pool" in r.stderr
