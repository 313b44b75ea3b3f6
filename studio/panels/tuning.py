"""Tuning: search the parameters against the labeled frames (:func:`wastseg.tune.tune`, in the
worker with progress), then offer the best preset — its changes against the current params, the
clipped paper P before and after on the worst frames — and apply it on request."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import viser

from studio.jobs import Job, Tune, labeled_frames
from studio.panels import act, fmt
from studio.sources import StudioError
from studio.state import StudioState

#: Trial budget offered at start, and its bounds.
DEFAULT_TRIALS: Final = 10
MAX_TRIALS: Final = 500


@dataclass
class TuningPanel:
    trials: Any
    space: Any
    run: Any
    cancel: Any
    progress: Any
    report: Any
    apply: Any
    job: Tune | None = None

    def show_job(self, state: StudioState, job: Job) -> None:
        finished = job.done or job.cancelled
        self.progress.visible = not finished
        self.progress.value = 100.0 * job.fraction
        self.cancel.visible = not finished
        if not isinstance(job, Tune):
            return
        self.job = job
        if not finished:
            self.report.content = f"{job.label}: trial {job.count} / {job.total}"
            return
        ok = job.done and not job.error and job.result is not None
        self.report.content = describe(state, job) if ok else (job.error or "cancelled")
        self.apply.disabled = not ok


def describe(state: StudioState, job: Tune) -> str:
    """The best preset: scores, its diff against the current params, before/after worst frames."""
    r = job.result
    head = (
        f"**Best of {r.n_trials} trials:** clipped paper P {fmt(r.start_value)} \u2192 "
        f"**{fmt(r.best_value)}** on {len(job.frames)} labeled frames"
    )
    diff = r.best_params.diff(state.params)
    lines = ["| parameter | current | best |", "|---|---|---|"]
    lines += [f"| `{k}` | {a} | **{b}** |" for k, (a, b) in sorted(diff.items())]
    table = "\n".join(lines) if diff else "The best preset is the current params."
    ba = ["| worst frames | before | after |", "|---|---|---|"]
    for k, i, p0, p1 in job.before_after:
        name = f"{state.sources[k].name}:{i}" if len(state.sources) > 1 else str(i)
        ba.append(f"| {name} | {fmt(p0)} | {fmt(p1)} |")
    return head + "\n\n" + table + "\n\n" + "\n".join(ba)


def start(state: StudioState, trials: int, space: str = "") -> None:
    """Tune on every labeled frame of the open recordings, from the current params, over the
    comma-separated ``space`` keys (empty: :data:`wastseg.tune.DEFAULT_SPACE`)."""
    frames = labeled_frames(state.sources)
    if not frames:
        raise StudioError("no labeled frame to tune on")
    n = int(trials)
    if not 1 <= n <= MAX_TRIALS:
        raise StudioError(f"trials must be in 1..{MAX_TRIALS}, got {n}")
    from wastseg.tune import parse_space  # optuna loads only when a study starts

    keys = parse_space(space)  # an unknown or fixed key: its one-line message, nothing started
    state.submit(Tune(state.sources, frames, state.params, state.pipeline_model(), n, space=keys))


def apply_best(state: StudioState, panel: TuningPanel) -> None:
    job = panel.job
    if job is None or job.result is None:
        raise StudioError("no tuning result to apply")
    n = len(job.result.best_params.diff(state.params))
    state.set_params(job.result.best_params)
    state.notify(f"applied the tuned preset ({n} changes)")


def build(server: viser.ViserServer, state: StudioState) -> TuningPanel:
    gui = server.gui
    with gui.add_folder("Tuning"):
        trials = gui.add_number("Trials", DEFAULT_TRIALS, min=1, max=MAX_TRIALS, step=1)
        space = gui.add_text(
            "Search keys",
            "",
            hint="comma-separated keys such as background.min_area_px,slic.px_per_superpixel; "
            "empty: the default space (superpixels, edges, regions, relabel weights)",
        )
        run = gui.add_button("Tune on labeled frames", hint="Optuna against the ground truth")
        run.on_click(lambda e: act(state, start, state, trials.value, space.value))
        cancel = gui.add_button("Cancel", visible=False)
        cancel.on_click(lambda e: state.cancel_jobs("tune"))
        progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        report = gui.add_markdown("")
        apply = gui.add_button("Apply the best preset", disabled=True)
    panel = TuningPanel(trials, space, run, cancel, progress, report, apply)
    apply.on_click(lambda e: act(state, apply_best, state, panel))
    return panel
