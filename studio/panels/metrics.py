"""Metrics: the frame's scores against its ground truth (when there is one), and "apply to
all frames": the current parameters on the whole recording, with progress and a summary."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import viser

from studio.jobs import ApplyAll, Job
from studio.panels import act, fmt, md_table
from studio.state import StudioState
from wastseg.metrics import FrameMetrics, SizeClass, Summary


@dataclass
class MetricsPanel:
    frame: Any
    apply: Any
    cancel: Any
    progress: Any
    summary: Any

    def show(self, metrics: FrameMetrics | None, has_gt: bool) -> None:
        self.frame.content = describe_frame(metrics, has_gt)

    def show_job(self, job: Job) -> None:
        finished = job.done or job.cancelled
        self.progress.visible = not finished
        self.progress.value = 100.0 * job.fraction
        self.cancel.visible = not finished
        if isinstance(job, ApplyAll):
            self.summary.content = describe_run(job)


#: The summary's paper means, raw and clipped (the ones with intervals).
_PAPER = ("paper_raw_objects", "paper_clipped_objects")


def describe_frame(m: FrameMetrics | None, has_gt: bool) -> str:
    if m is None:
        return "No ground truth for this frame." if not has_gt else "No result yet."
    kinds = Counter(o.error for o in m.objects)
    rows = [
        ("paper P (raw / clipped)", f"{fmt(m.paper_raw)} / {fmt(m.paper_clipped)}"),
        ("overlap P / R / F", f"{fmt(m.overlap_p)} / {fmt(m.overlap_r)} / {fmt(m.overlap_f)}"),
        ("boundary P / R / F", f"{fmt(m.boundary_p)} / {fmt(m.boundary_r)} / {fmt(m.boundary_f)}"),
        ("%75", fmt(m.pct75)),
        ("objects (GT / found)", f"{m.n_gt} / {m.n_pred}"),
        ("errors", ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) or "none"),
    ]
    return "**This frame vs ground truth**\n\n" + md_table(rows)


def describe_run(job: ApplyAll) -> str:
    rows = job.rows
    if not rows:
        return ""
    state = "cancelled" if job.cancelled else ("done" if job.done else "running")
    ms = sorted(r.ms for r in rows if not r.error)
    med = ms[len(ms) // 2] if ms else float("nan")
    head = (
        f"**All frames ({state}): {len(rows)} / {job.total}**, "
        f"{sum(r.n_objects for r in rows)} objects, median {fmt(med, 'ms')} a frame"
    )
    errors = [r for r in rows if r.error]
    if errors:
        head += f"  \n{len(errors)} unreadable: {errors[0].error}"
    # the intervals once the run has ended: bootstrapping after every frame of a long
    # recording would cost the interactive updates between frames a few seconds in all
    finished = job.done or job.cancelled
    summ = job.summary(ci=finished)
    if not summ:
        return head
    lines = ["| scenes | frames | paper P raw | clipped | overlap F | boundary F | %75 |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for kind, s in summ.items():
        lines.append(_summary_row(kind, s))
    table = head + "\n\n" + "\n".join(lines)
    if not finished:
        return table
    # the intervals in a table of their own: beside the means they wrap every row of the
    # narrow panel onto three lines
    ci = ["| scenes | P raw 95 % | clipped 95 % |", "|---|---|---|"]
    for kind, s in summ.items():
        raw, clipped = (_interval(s.ci.get(a)) for a in _PAPER)
        ci.append(f"| {kind} | {raw} | {clipped} |")
    note = (
        "95 % intervals over resampled frames. A few small objects decide the raw mean; "
        "compare parameter sets by the clipped one."
    )
    return table + "\n\n" + "\n".join(ci) + "\n\n" + note + "\n\n" + describe_sizes(job.by_size())


def describe_sizes(classes: list[SizeClass]) -> str:
    """All frames' objects by size (COCO's areas): how much of the raw mean each class costs."""
    lines = [
        "**By object size** (visible px; small < 32², medium < 96²)",
        "",
        "| size | objects | P raw | clipped | cost of raw |",
        "|---|---|---|---|---|",
    ]
    for c in classes:
        lines.append(
            f"| {c.name} | {c.n_objects} | {fmt(c.paper_raw)} | {fmt(c.paper_clipped)} "
            f"| {fmt(c.raw_cost)} |"
        )
    return "\n".join(lines)


def _summary_row(kind: str, s: Summary) -> str:
    raw, clipped = (fmt(getattr(s, a)) for a in _PAPER)
    return (
        f"| {kind} | {s.n_frames} | {raw} | {clipped} "
        f"| {fmt(s.overlap_f)} | {fmt(s.boundary_f)} | {fmt(s.pct75)} |"
    )


def _interval(ci: tuple[float, float] | None) -> str:
    if ci is None or ci[0] != ci[0] or ci[1] != ci[1]:  # none, or NaN bounds
        return "\u2013"
    return f"[{fmt(ci[0], digits=2)}, {fmt(ci[1], digits=2)}]"


def apply_all(state: StudioState) -> None:
    """Run the current params and belt model on every non-belt frame of the recording."""
    src = state.source
    belt = set(src.rec.belt_indices())
    idx = [i for i in range(len(src)) if i not in belt]
    state.submit(ApplyAll(src, idx, state.params, state.pipeline_model()))


def build(server: viser.ViserServer, state: StudioState) -> MetricsPanel:
    gui = server.gui
    with gui.add_folder("Metrics"):
        frame = gui.add_markdown("")
        apply = gui.add_button("Apply to all frames", hint="current params, every scene frame")
        apply.on_click(lambda e: act(state, apply_all, state))
        cancel = gui.add_button("Cancel", visible=False)
        cancel.on_click(lambda e: state.cancel_jobs("apply"))
        progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        summary = gui.add_markdown("")
    return MetricsPanel(frame, apply, cancel, progress, summary)
