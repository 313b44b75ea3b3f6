"""``wastseg bench-io [REC]``: recording I/O speed beside bare ``mcap`` iteration.

Without REC, a ~1 GB recording of synthetic scenes is written to a temporary folder first
(about 20 distinct rendered frames written over and over with new timestamps, so chunks
compress as real ones do). Reports medians over ``--repeats`` runs of:

- open: ``open_recording`` vs ``mcap``'s ``make_reader(...).get_summary()``;
- random access: ``rec[i]`` at random indices (cold cache: a fresh recording per repeat) vs
  ``iter_messages(topics, starting_at=t, ending_before=t + 1)`` of the same frame's messages;
- sequential: ``rec.frames()`` over the whole file, every frame's colour and depth decoded and
  touched, vs ``iter_messages(topics)`` (bare: no image decoding), in frames per second. The
  two alternate run by run, and the time ratio is the median of each pair's ratio, so that a
  shared machine's changing load weighs on both alike.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from wastseg.errors import WastsegError
from wastseg.io import RecordingWriter, open_recording

#: Floors from DESIGN §9 / the I/O issue.
RANDOM_MS_FLOOR = 50.0
SEQUENTIAL_RATIO_FLOOR = 1.3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench-io",
        help="benchmark recording open, random access and sequential decode",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("recording", metavar="REC", nargs="?", help="an .mcap file (default: generate)")
    p.add_argument("--size-gb", type=float, default=1.0, help="size of the generated recording")
    p.add_argument("--repeats", type=int, default=5, help="runs per measurement (median)")
    p.add_argument("--random-frames", type=int, default=40, help="random frames per run")
    p.add_argument(
        "--color-format",
        choices=["jpeg", "png", "rgb8"],
        default="jpeg",
        help="colour format of the generated recording (default jpeg, the writer's default)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1 or args.size_gb <= 0 or args.random_frames < 1:
        raise WastsegError("--repeats and --random-frames must be >= 1, --size-gb > 0")
    with tempfile.TemporaryDirectory(prefix="wastseg-bench-io-") as tmp:
        if args.recording is None:
            path = Path(tmp) / "bench.mcap"
            t0 = time.perf_counter()
            n = generate(path, args.size_gb, args.seed, color_format=args.color_format)
            print(
                f"generated {path.stat().st_size / 1e9:.2f} GB, {n} frames in "
                f"{time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
            )
        else:
            path = Path(args.recording)
        report = bench(path, args.repeats, args.random_frames, args.seed)
    sys.stdout.write(report)
    return 0


def generate(path: Path, size_gb: float, seed: int, color_format: str = "jpeg") -> int:
    """Write ~``size_gb`` GB of synthetic frames to ``path``; returns the frame count."""
    from wastseg.synth import generate as synth_generate

    distinct = list(synth_generate(16, "mixed", seed, belt_frames=4))
    step = 1_000_000_000 // 30
    t0 = distinct[0][0].timestamp_ns
    target = int(size_gb * 1e9)
    n = 0
    with RecordingWriter(path, color_format=color_format) as w:
        while True:
            frame, gt = distinct[n % len(distinct)]
            w.write(_retimed(frame, t0 + n * step), gt)
            n += 1
            if n % 64 == 0 and _written(path, w) >= target:
                break
    return n


def _retimed(frame, t_ns: int):  # noqa: ANN001, ANN202
    from wastseg.types import Frame

    return Frame(frame.rgb, frame.depth, frame.intrinsics, t_ns, frame.key)


def _written(path: Path, w: RecordingWriter) -> int:
    w._stream.flush()  # noqa: SLF001 - the benchmark peeks at the temporary file's size
    return os.fstat(w._stream.fileno()).st_size  # noqa: SLF001


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    return _median_times(fn, repeats)[0]


def _median_times(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds (all threads of this process) of ``fn()``."""
    wall, cpu = _times(fn, repeats)
    return statistics.median(wall), statistics.median(cpu)


def _times(fn: Callable[[], object], repeats: int) -> tuple[list[float], list[float]]:
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), _cpu_s()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(_cpu_s() - c)
    return wall, cpu


def _paired_times(
    ours: Callable[[], object], bare: Callable[[], object], repeats: int
) -> tuple[float, float, float, float, float]:
    """Runs of ``ours`` and ``bare`` alternated (so both see the same load on a shared
    machine): median wall and CPU seconds of each, and the median of the per-pair ratios of
    wall times."""
    w_o, c_o, w_b, c_b = [], [], [], []
    for _ in range(repeats):
        (w,), (c,) = _times(ours, 1)
        w_o.append(w)
        c_o.append(c)
        (w,), (c,) = _times(bare, 1)
        w_b.append(w)
        c_b.append(c)
    med = statistics.median
    ratio = med(o / b for o, b in zip(w_o, w_b, strict=True))
    return med(w_o), med(c_o), med(w_b), med(c_b), ratio


def bench(path: Path, repeats: int, n_random: int, seed: int) -> str:
    with open_recording(path) as rec:
        n = len(rec)
        topics = [rec.info.color_topic, rec.info.depth_topic]
        times = rec.timestamps_ns.copy()
        size = rec.info.size_bytes
        res = f"{rec.info.width}x{rec.info.height}"
        comp = ",".join(rec.info.compressions)

    def bare_open() -> None:
        with open(path, "rb") as f:
            make_reader(f).get_summary()

    def our_open() -> None:
        open_recording(path).close()

    rng = np.random.default_rng(seed)
    picks = [rng.integers(0, n, n_random) for _ in range(repeats)]

    def random_ours(run_picks: list[np.ndarray]) -> float:
        out = []
        for idx in run_picks:
            with open_recording(path) as r:
                t = time.perf_counter()
                for i in idx:
                    r[int(i)]
                out.append((time.perf_counter() - t) / len(idx))
        return statistics.median(out)

    def random_bare(run_picks: list[np.ndarray]) -> float:
        out = []
        for idx in run_picks:
            with open(path, "rb") as f:
                reader = make_reader(f)
                reader.get_summary()
                t = time.perf_counter()
                for i in idx:
                    ti = int(times[i])
                    for _ in reader.iter_messages(
                        topics=topics, starting_at=ti, ending_before=ti + 1
                    ):
                        pass
                out.append((time.perf_counter() - t) / len(idx))
        return statistics.median(out)

    def seq_ours() -> None:
        # Every frame fully usable: colour and depth are decoded eagerly by frames(); touching
        # both here keeps the figure honest should decoding ever become lazy.
        with open_recording(path) as r:
            for f in r.frames():
                f.rgb.shape, f.depth.shape  # noqa: B018

    def seq_bare() -> None:
        with open(path, "rb") as f:
            for _ in make_reader(f).iter_messages(topics=topics):
                pass

    o_ours, o_bare = _median_time(our_open, repeats), _median_time(bare_open, repeats)
    r_ours, r_bare = random_ours(picks), random_bare(picks)
    s_ours, c_ours, s_bare, c_bare, seq_ratio = _paired_times(seq_ours, seq_bare, repeats)
    fps_ours, fps_bare = n / s_ours, n / s_bare
    lines = [
        f"recording    {path} ({size / 1e9:.2f} GB, {n} frames {res}, {comp})",
        f"medians of {repeats} runs on {os.cpu_count()} CPUs (load average before: "
        f"{os.getloadavg()[0]:.1f})",
        "",
        "| measure | wastseg | bare mcap | ratio |",
        "| --- | ---: | ---: | ---: |",
        f"| open | {o_ours * 1e3:.1f} ms | {o_bare * 1e3:.1f} ms | {o_ours / o_bare:.2f} |",
        f"| random access, ms/frame ({n_random} random frames, cold cache) | {r_ours * 1e3:.1f} "
        f"| {r_bare * 1e3:.1f} | {r_ours / r_bare:.2f} |",
        f"| sequential, frames/s | {fps_ours:.1f} | {fps_bare:.1f} | {seq_ratio:.2f} (time, "
        "median of pairs) |",
        f"| sequential, CPU ms/frame (all threads) | {c_ours / n * 1e3:.2f} "
        f"| {c_bare / n * 1e3:.2f} | {c_ours / c_bare:.2f} |",
        "",
        f"random access {'meets' if r_ours * 1e3 <= RANDOM_MS_FLOOR else 'MISSES'} the "
        f"{RANDOM_MS_FLOOR:.0f} ms floor; sequential "
        f"{'meets' if seq_ratio <= SEQUENTIAL_RATIO_FLOOR else 'MISSES'} the "
        f"{SEQUENTIAL_RATIO_FLOOR}x floor",
    ]
    return "\n".join(lines) + "\n"
