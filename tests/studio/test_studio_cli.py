"""The ``wastseg-studio`` command: argument resolution, one-line errors, the real entry point."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from studio.__main__ import DEMO, configure, is_loopback, main, parser
from studio.sources import Source, StudioError, Workdir
from wastseg.background import GmmModel
from wastseg.io import open_recording, write_recording
from wastseg.io.dataset import DatasetFrame, SourceInfo, write_dataset


@pytest.fixture(scope="module")
def bare(small_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small recording's 4 scenes without ground truth and without belt frames."""
    path = tmp_path_factory.mktemp("bare") / "bare.mcap"
    with open_recording(small_recording) as rec:
        write_recording(path, [rec[i] for i in range(8, 12)])
    return path


@pytest.fixture(scope="module")
def dataset(bare: Path, small_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ground-truth dataset of ``bare`` (its frames' labels from the small recording)."""
    out = tmp_path_factory.mktemp("ds") / "gt"
    with open_recording(small_recording) as src, open_recording(bare) as rec:
        frames = [
            DatasetFrame(i, int(rec.timestamps_ns[i]), src.ground_truth(8 + i).labels)
            for i in range(len(rec))
        ]
    write_dataset(out, frames, source=SourceInfo(str(bare), bare.stat().st_size, "0" * 64))
    return out


def _args(*argv: str):
    return parser().parse_args(list(argv))


def test_no_recording_opens_the_demo(tmp_path: Path) -> None:
    if not DEMO.is_file():
        pytest.skip(f"{DEMO} is absent")
    cfg = configure(_args("--workdir", str(tmp_path)))
    assert [s.path for s in cfg["sources"]] == [DEMO]
    src, idx = cfg["learn"]  # the demo's own belt frames train the model at start
    assert src is cfg["sources"][0] and idx == list(range(20))


def test_background_options(small_recording: Path, tmp_path: Path) -> None:
    cfg = configure(_args(str(small_recording), "--background", "plane"))
    assert cfg["params"].background.mode == "plane" and "learn" not in cfg
    cfg = configure(_args(str(small_recording), "--background", str(small_recording)))
    src, idx = cfg["learn"]
    assert src.path == small_recording and idx == list(range(8))
    with open_recording(small_recording) as rec:
        from wastseg.background import fit_gmm
        from wastseg.params import Params

        model = fit_gmm([rec[0], rec[1]], Params().background)
    model.save(tmp_path / "m.npz")
    cfg = configure(_args(str(small_recording), "--background", str(tmp_path / "m.npz")))
    assert cfg["model"].key == model.key and cfg["params"].background.mode == "gmm"


def test_no_belt_frames_falls_back_to_a_plane_with_a_message(bare: Path) -> None:
    cfg = configure(_args(str(bare)))
    assert cfg["params"].background.mode == "plane"
    assert "no belt-only frames" in cfg["message"]


def test_gt_dataset_gives_ground_truth_by_log_time(bare: Path, dataset: Path) -> None:
    cfg = configure(_args(str(bare), "--gt", str(dataset)))
    src: Source = cfg["sources"][0]
    assert src.has_ground_truth and not src.rec.has_ground_truth
    gt = src.ground_truth(1)
    assert gt is not None and gt.labels.shape == src.rec.intrinsics.shape and gt.labels.max() > 0
    assert src.ground_truth(1) is gt  # cached


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["/nonexistent/x.mcap"], "x.mcap: cannot open"),
        (["{rec}", "--background", "/nonexistent/m.npz"], "m.npz"),
        (["{rec}", "--params", "{bad_toml}"], "unknown key relabel.nope"),
        (["{rec}", "--params", "{good_toml}", "--preset", "paper"], "not both"),
        (["{rec}", "--workdir", "/nonexistent/dir"], "work folder does not exist"),
        (["{rec}", "--gt", "/nonexistent/ds"], "no such dataset folder"),
        (["{rec}", "--background", "{small_npz}"], "model is 4x3 but small.mcap is 640x480"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], message: str, small_recording: Path, tmp_path: Path, capsys
) -> None:
    bad, good = tmp_path / "bad.toml", tmp_path / "good.toml"
    bad.write_text("[relabel]\nnope = 1\n")
    good.write_text("")
    small = GmmModel(
        np.ones((1, 3, 4), np.float32), np.ones((1, 3, 4), np.float32),
        np.ones((1, 3, 4), np.float32), 1,
    )  # fmt: skip
    small.save(tmp_path / "small.npz")
    subs = {
        "{rec}": str(small_recording), "{bad_toml}": str(bad), "{good_toml}": str(good),
        "{small_npz}": str(tmp_path / "small.npz"),
    }  # fmt: skip
    code = main([subs.get(a, a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("wastseg-studio: error: ") and err.count("\n") == 1, err
    assert message in err and "Traceback" not in err


def test_binding_beyond_loopback_warns(capsys) -> None:
    assert main(["--host", "0.0.0.0", "/nonexistent/x.mcap"]) == 2
    err = capsys.readouterr().err
    assert "warning: listening on 0.0.0.0:8080" in err and "no authentication" in err
    assert main(["/nonexistent/x.mcap"]) == 2
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("host", "loop"),
    [("127.0.0.1", True), ("::1", True), ("localhost", True), ("127.0.0.2", True),
     ("0.0.0.0", False), ("192.168.1.5", False), ("example.org", False)],
)  # fmt: skip
def test_is_loopback(host: str, loop: bool) -> None:
    assert is_loopback(host) is loop


def test_workdir_paths_stay_inside(tmp_path: Path) -> None:
    w = Workdir(tmp_path)
    assert w.path("presets", "a.b-c_1", ".toml") == (tmp_path / "presets" / "a.b-c_1.toml")
    assert w.path("models", "belt.npz", ".npz").name == "belt.npz"
    for bad in ("..", "../x", "a/b", "/abs", "a\\b", ".x", "", "a" * 65, "x..y", "ä"):
        with pytest.raises(StudioError, match="not a valid name"):
            w.path("presets", bad, ".toml")
    with pytest.raises(StudioError, match="unknown work folder"):
        w.path("../etc", "x", ".toml")
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "z.toml").write_text("")
    (tmp_path / "presets" / "notes.txt").write_text("")
    assert w.names("presets", ".toml") == ["z"]


def test_the_entry_point_serves_the_page_and_stops_on_ctrl_c(
    small_recording: Path, tmp_path: Path, port: int
) -> None:
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "studio", str(small_recording), "--port", str(port),
           "--workdir", str(tmp_path)]  # fmt: skip
    # started with SIGINT ignored, as a script's background job is: Ctrl-C must still stop it
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        line = proc.stderr.readline()
        assert f"open http://127.0.0.1:{port}" in line, line
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
                    page = r.read().decode("utf-8", "replace")
                break
            except OSError:
                assert time.monotonic() < deadline, "no page"
                time.sleep(0.2)
        assert "<html" in page.lower()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = None
        rest = proc.stderr.read()
    assert code == 0, f"exit code {code} after Ctrl-C; stderr: {rest[-3000:]}"
    assert "Traceback" not in rest
