"""``wastseg synth OUT.mcap``: write a synthetic RGB-D belt recording with ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from wastseg.cli._common import Progress
from wastseg.errors import WastsegError
from wastseg.io.writer import RecordingWriter
from wastseg.synth import SynthConfig, generate


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="write a synthetic dusty-belt RGB-D recording with ground truth",
        description="Render synthetic RGB-D frames of a dusty conveyor belt (an Xtion-like "
        "structured-light camera 1.2 m above it) carrying stones, bricks and wood, and write "
        "them with instance ground truth to an MCAP recording. Empty-belt frames (for the "
        "background model) come first. The same arguments always give the same frames.",
    )
    p.add_argument("out", metavar="OUT.mcap", help="recording to write")
    p.add_argument("--frames", type=int, default=20, help="scene frames (default 20)")
    p.add_argument(
        "--kind",
        choices=("simple", "complex", "mixed"),
        default="mixed",
        help="isolated objects, touching/stacked ones, or alternating (default mixed)",
    )
    p.add_argument("--seed", type=int, default=0, help="recording seed (default 0)")
    p.add_argument("--belt-frames", type=int, default=0, help="empty-belt frames before the scenes")
    p.add_argument(
        "--belt-out", metavar="BELT.mcap", help="write the empty-belt frames to this file instead"
    )
    p.add_argument(
        "--config",
        metavar="SYNTH.toml",
        help="overrides of the scene model's settings (wastseg.synth.SynthConfig fields: "
        "camera, sensor noise, belt, objects), e.g. another sensor",
    )
    p.add_argument("--family", choices=("foxglove", "ros2"), default="foxglove")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument("--color", choices=("jpeg", "png", "rgb8"), default="jpeg")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name in ("frames", "belt_frames", "seed"):
        if getattr(args, name) < 0:
            raise WastsegError(
                f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}"
            )
    out = Path(args.out)
    belt_out = Path(args.belt_out) if args.belt_out else None
    if belt_out is not None and belt_out.resolve() == out.resolve():
        raise WastsegError(f"{out}: --belt-out must name a different file")
    for path in (out, belt_out):
        if path is not None and not path.parent.is_dir():
            raise WastsegError(f"{path}: folder {path.parent} does not exist")
    opts = {"family": args.family, "compression": args.compression, "color_format": args.color}
    progress = Progress("synth", args.frames + args.belt_frames)
    config = SynthConfig.load(args.config) if args.config else None
    stream = generate(
        args.frames, args.kind, args.seed, belt_frames=args.belt_frames, config=config
    )
    with RecordingWriter(out, **opts) as w:
        if belt_out is not None:
            with RecordingWriter(belt_out, **opts) as wb:
                for _ in range(args.belt_frames):
                    wb.write(*next(stream))
                    progress.step()
        for frame, gt in stream:
            w.write(frame, gt)
            progress.step()
    return 0
