"""``wastseg info REC [--json] [--check]``: what a recording holds, and whether it reads."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import warnings

from wastseg.edges import estimate_step_mm, radius_for_step, step_level_mm
from wastseg.errors import RecordingError, RecordingWarning
from wastseg.io.recording import Recording, RecordingInfo, open_recording
from wastseg.params import EdgeParams
from wastseg.types import NS_PER_S

EXIT_PROBLEMS = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="describe a recording (topics, frames, intrinsics, ground truth)",
        description="Describe an MCAP recording: topics, schemas, encodings, frame count, "
        "resolution, duration, intrinsics, the depth sensor's step between depth values "
        "(measured on the first frame, with the crease radius and least step edge the edges "
        "take for it), "
        "compression and ground truth. With --check, decode "
        "every frame and list each problem on one line (exit status 1 if there is any).",
    )
    p.add_argument("recording", metavar="REC", help="an .mcap file")
    p.add_argument("--json", action="store_true", help="print the description as JSON")
    p.add_argument(
        "--check", action="store_true", help="decode every frame; list problems, exit 1 if any"
    )
    p.add_argument("--color-topic", help="colour image topic (default: found by schema)")
    p.add_argument("--depth-topic", help="depth image topic (default: found by encoding)")
    p.add_argument("--calibration-topic", help="camera calibration topic")
    p.add_argument(
        "--pair-tolerance-ms",
        type=float,
        default=20.0,
        help="pair colour and depth messages at most this far apart (default 20)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Warnings raised while opening are shown only once the file opened: an error then stands
    # alone on stderr as one line.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecordingWarning)
        rec = open_recording(
            args.recording,
            color_topic=args.color_topic,
            depth_topic=args.depth_topic,
            calibration_topic=args.calibration_topic,
            pair_tolerance_ns=round(args.pair_tolerance_ms * 1e6),
        )
    with rec:
        if not args.check:
            for w in caught:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        problems: list[str] | None = None
        if args.check:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecordingWarning)  # listed as problems instead
                problems = rec.check()
        info = rec.info
        step = depth_step(rec)
        if args.json:
            d = info.to_dict()
            d["depth_step"] = step
            if problems is not None:
                d["problems"] = problems
            json.dump(d, sys.stdout, indent=2)
            sys.stdout.write("\n")
        else:
            sys.stdout.write(format_info(info, rec, step))
            if problems is not None:
                sys.stdout.write(format_problems(problems, len(rec)))
    return EXIT_PROBLEMS if problems else 0


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"  # pragma: no cover


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = dt.datetime.fromtimestamp(ns / NS_PER_S, tz=dt.UTC)
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def depth_step(rec: Recording) -> dict | None:
    """The depth sensor's step between neighbouring depth values, measured on the first
    frame that decodes (:func:`wastseg.edges.estimate_step_mm` over its pixels with depth; 0
    and 0 when it has too few), and the crease radius and the least step edge (mm, before the
    frame's noise term) the default edge parameters take for it; None when none of the first
    three frames decodes."""
    for i in range(min(len(rec), 3)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecordingWarning)
                frame = rec[i]
        except RecordingError:
            continue
        valid = frame.depth > 0
        step, median = estimate_step_mm(frame.depth, valid)
        return {
            "frame": i,
            "step_mm": round(step, 2),
            "at_depth_mm": round(median, 1),
            "crease_radius_px": radius_for_step(step, median, frame.intrinsics.fx, EdgeParams()),
            "step_edge_mm": round(step_level_mm(step, EdgeParams()), 2),
        }
    return None


def _step_line(step: dict | None) -> str:
    if step is None:
        return "depth step    - (no frame decodes)"
    if step["at_depth_mm"] <= 0:
        return f"depth step    - (too few pixels with depth in frame {step['frame']})"
    where = f"at {step['at_depth_mm'] / 1000:.2f} m (frame {step['frame']})"
    if step["step_mm"] <= 0:
        return f"depth step    none seen {where}"
    return (
        f"depth step    {step['step_mm']:.1f} mm {where}; creases over "
        f"{step['crease_radius_px']} px, step edges from {step['step_edge_mm']:.0f} mm"
    )


def format_info(info: RecordingInfo, rec: Recording, step: dict | None = None) -> str:
    """The person-readable description ``wastseg info`` prints (``step``: :func:`depth_step`,
    one line more)."""
    k = info.intrinsics
    topic_by_name = {t.topic: t for t in info.topics}
    color, depth = topic_by_name[info.color_topic], topic_by_name[info.depth_topic]
    lines = [
        f"recording     {info.path}",
        f"size          {_size(info.size_bytes)} ({info.size_bytes} bytes)",
        f"profile       {info.profile or '(none)'}; written by {info.library or '(unknown)'}",
        f"compression   {', '.join(info.compressions) or '-'} ({info.chunk_count} chunk"
        f"{'' if info.chunk_count == 1 else 's'})",
        f"time          {_time(info.start_ns)} .. {_time(info.end_ns)} ({info.duration_s:.3f} s)",
        f"frames        {info.frame_count} at {info.width}x{info.height}",
        f"colour        {color.topic} ({color.schema}, {color.image_encoding or '?'})",
        f"depth         {depth.topic} ({depth.schema}, {depth.image_encoding or '?'})",
        f"intrinsics    fx={k.fx:.2f} fy={k.fy:.2f} cx={k.cx:.2f} cy={k.cy:.2f} "
        f"from {info.intrinsics_source}",
    ]
    if step is not None or len(rec):
        lines.append(_step_line(step))
    if info.has_ground_truth:
        kinds = ", ".join(f"{n} {kind}" for kind, n in info.scene_kind_counts.items() if n)
        lines.append(
            f"ground truth  {info.ground_truth_frames} frames ({kinds or 'no scene kinds'})"
        )
    else:
        lines.append("ground truth  none")
    summary = "complete" if info.summary_complete else "missing or damaged (data section scanned)"
    lines.append(f"summary       {summary}")
    if info.chunks_skipped:
        lines.append(f"chunks skipped at offsets {', '.join(map(str, info.chunks_skipped))}")
    lines.append("topics")
    w = max(len(t.topic) for t in info.topics)
    for t in info.topics:
        enc = t.message_encoding
        image = ""
        if t.image_encoding:
            image = f"  {t.image_encoding}"
            if t.width:
                image += f" {t.width}x{t.height}"
        schema = t.schema or "(no schema)"
        lines.append(f"  {t.topic:<{w}}  {t.message_count:>7} msgs  {schema} ({enc}){image}")
    return "\n".join(lines) + "\n"


def format_problems(problems: list[str], n_frames: int) -> str:
    if not problems:
        return f"check         {n_frames} frames decoded, no problem\n"
    head = f"check         {len(problems)} problem(s) in {n_frames} frames:\n"
    return head + "".join(f"  {p}\n" for p in problems)
