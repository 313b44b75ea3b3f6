"""bench-io's report on a tiny recording (the figures themselves are never asserted)."""

from __future__ import annotations

from wastseg.cli.bench_io import _paired_times, bench
from wastseg.io import write_recording


def test_report_names_every_measure(tmp_path, rh):
    path = write_recording(tmp_path / "a.mcap", [rh.make_frame(i) for i in range(6)])
    report = bench(path, repeats=1, n_random=2, seed=0)
    assert "6 frames 32x24" in report
    for row in ("| open |", "| random access", "| sequential, frames/s |", "CPU ms/frame"):
        assert row in report
    assert "median of pairs" in report
    assert "the 50 ms floor" in report and "the 1.3x floor" in report


def test_paired_runs_alternate():
    calls: list[str] = []
    out = _paired_times(lambda: calls.append("ours"), lambda: calls.append("bare"), 3)
    assert calls == ["ours", "bare"] * 3
    assert len(out) == 5 and all(v >= 0 for v in out)
