"""Failure browser, stage blame and tuning panel: a real ViserServer, driven through its widgets."""

from __future__ import annotations

import time

import numpy as np
import pytest

from studio.jobs import ScanFailures, Tune
from studio.panels.failures import ALL_BLAMED, OVERLAY_TITLES
from studio.state import View
from wastseg.blame import blame
from wastseg.metrics import evaluate_frame
from wastseg.params import Params
from wastseg.pipeline import run
from wastseg.viz.failures import EVIDENCE_COLOUR, OBJECT_ERROR_COLOURS, composite

SCENES = (8, 9, 10, 11)  # the labeled frames of the small recording


def press(button) -> None:
    button.value = True


def settle(app) -> None:
    assert app.worker.wait_idle(120), "studio did not settle"
    assert not app.worker.errors, app.worker.errors


@pytest.fixture(scope="module")
def scanned(app):
    """The shared app after "score all labeled frames" with the default params."""
    app.state.set_params(Params())
    app.state._set(layers=View(0, 0, Params()).layers)
    settle(app)
    press(app.failures.scan)
    settle(app)
    return app


def test_scan_lists_the_labeled_frames_worst_first(scanned) -> None:
    app = scanned
    job = app.failures.job
    assert isinstance(job, ScanFailures) and job.done and not job.error
    assert sorted(r.index for r in job.rows) == list(SCENES)
    assert not app.failures.progress.visible
    options = list(app.failures.frames.options)
    assert len(options) == len(SCENES)
    ranked = [app.failures.entries[o] for o in options]
    by_frame = {(r.source, r.index): r.metrics.paper_clipped for r in job.rows}
    scores = [by_frame[k] for k in ranked]
    assert scores == sorted(scores)  # worst first
    assert options[0].startswith("1. frame ") and " · P " in options[0] and " · F " in options[0]
    assert app.failures.chart.image.shape == (120, 320, 3)


def test_choosing_a_row_jumps_to_that_frame_with_its_score(scanned) -> None:
    app = scanned
    options = list(app.failures.frames.options)
    for title in (options[1], options[0]):
        app.failures.frames.value = title
        settle(app)
        k, i = app.failures.entries[title]
        assert (app.state.view().source, app.state.view().frame) == (k, i)
        row = next(r for r in app.failures.job.rows if r.index == i)
        assert app.worker.rendered.metrics.paper_clipped == pytest.approx(row.metrics.paper_clipped)


def test_error_overlay_colours_each_gt_object_by_its_error(scanned) -> None:
    app = scanned
    app.failures.frames.value = app.failures.frames.options[0]  # the worst frame
    app.failures.overlay.value = OVERLAY_TITLES["errors"]
    settle(app)
    assert app.state.view().failure_layer == "errors"
    r = app.worker.rendered
    rgba = app.scene.failure_rgba
    assert rgba is not None and rgba.shape == (*r.gt.labels.shape, 4)
    kinds = set()
    for o in r.metrics.objects:
        ys, xs = np.nonzero(r.gt.labels == o.gt_id)
        assert (rgba[ys, xs, :3] == OBJECT_ERROR_COLOURS[o.error]).all(), o
        kinds.add(o.error)
    assert kinds - {"ok"}, "the worst frame should have an error"
    assert (rgba[r.gt.labels == 0, 3] == 0).all()
    sent = app.scene.sent["failures"]
    app.state.set_overlays(boxes=not app.state.view().boxes)  # unrelated: nothing re-sent
    settle(app)
    assert app.scene.sent["failures"] == sent and app.scene.failure_rgba is rgba
    app.state.set_overlays(boxes=not app.state.view().boxes)
    app.failures.overlay.value = OVERLAY_TITLES["none"]
    settle(app)
    assert app.scene.failure_rgba is None


def test_blame_rows_and_evidence_overlay(scanned) -> None:
    app = scanned
    app.failures.frames.value = app.failures.frames.options[0]
    settle(app)
    r = app.worker.rendered
    expected = blame(r.result, r.gt)
    assert expected, "the worst frame should have a blamed error"
    assert [(b.gt_id, b.stage) for b in r.blames] == [(b.gt_id, b.stage) for b in expected]
    text = app.failures.blame_rows.content
    for b in expected:
        assert f"| {b.gt_id} | {b.error} | {b.stage} | {b.reason} |" in text
    options = list(app.failures.blame_pick.options)
    assert options[0] == ALL_BLAMED and len(options) == len(expected) + 1
    app.failures.blame_pick.value = options[1]
    settle(app)
    v = app.state.view()
    assert v.failure_layer == "evidence" and v.blame_gt == expected[0].gt_id
    rgba = app.scene.failure_rgba
    np.testing.assert_array_equal(rgba[..., 3] > 0, expected[0].evidence)
    assert (rgba[expected[0].evidence, :3] == EVIDENCE_COLOUR).all()
    app.failures.blame_pick.value = ALL_BLAMED
    settle(app)
    union = np.logical_or.reduce([b.evidence for b in expected])
    np.testing.assert_array_equal(app.scene.failure_rgba[..., 3] > 0, union)


def test_tuning_three_trials_offers_a_preset_that_apply_installs(scanned) -> None:
    app = scanned
    # no borderline region ever accepted, huge superpixels, no neck cuts: touching objects
    # stay merged; three seeded trials find a better preset (which one depends on the sampler:
    # wastseg.tune's own tests check how much better a study gets)
    bad = Params().update(
        {
            "slic.px_per_superpixel": 600,
            "ambiguous.score_threshold": 1.0,
            "refine.split_necks": False,
        }
    )
    app.state.set_params(bad)
    settle(app)
    panel = app.tuning
    assert panel.apply.disabled
    panel.trials.value = 3
    press(panel.run)
    settle(app)
    job = panel.job
    assert isinstance(job, Tune) and job.done and not job.error, job and job.error
    res = job.result
    assert res.n_trials == 3 and res.best_value > res.start_value
    assert "Best of 3 trials" in panel.report.content
    assert len(job.before_after) == 3
    for k, i, p0, _ in job.before_after:
        frame, gt = app.state.sources[k].rec[i], app.state.sources[k].ground_truth(i)
        got = evaluate_frame(run(frame, app.state.model, bad).labels, gt.labels).paper_clipped
        assert got == pytest.approx(p0)
    diff = res.best_params.diff(bad)
    assert diff, "3 trials from a bad start should find another preset"
    for key in diff:
        assert f"`{key}`" in panel.report.content
    assert not panel.apply.disabled
    press(panel.apply)
    settle(app)
    assert app.state.params == res.best_params != bad
    assert "applied the tuned preset" in app.state.message


def test_error_overlay_colours_the_point_cloud_when_asked(scanned) -> None:
    app = scanned
    app.failures.frames.value = app.failures.frames.options[0]
    app.failures.overlay.value = OVERLAY_TITLES["errors"]
    settle(app)
    normal = app.scene._pc.colors.copy()
    app.failures.opacity.value = 1.0  # overlay colours exactly, not blended
    app.failures.in_3d.value = True
    settle(app)
    r = app.worker.rendered
    cloud = app.scene.cloud
    want = cloud.colours(composite(r.frame.rgb, app.scene.failure_rgba))
    np.testing.assert_array_equal(app.scene._pc.colors, want)
    obj = next(o for o in r.metrics.objects if o.error != "ok")
    on_obj = (r.gt.labels.reshape(-1) == obj.gt_id)[cloud.pixels]
    assert on_obj.any()
    assert (app.scene._pc.colors[on_obj] == OBJECT_ERROR_COLOURS[obj.error]).all()
    app.failures.in_3d.value = False
    settle(app)
    np.testing.assert_array_equal(app.scene._pc.colors, normal)
    app.failures.in_3d.value = True  # on again: coloured again
    settle(app)
    np.testing.assert_array_equal(app.scene._pc.colors, want)
    app.failures.in_3d.value = False
    app.failures.opacity.value = 0.7
    app.failures.overlay.value = OVERLAY_TITLES["none"]
    settle(app)


def test_tuning_searches_the_keys_the_operator_names(scanned) -> None:
    """The search box names the keys: a foreground area that drops every object is found
    again, and nothing else moves; an unknown or model-fitting key is refused at the click."""
    app = scanned
    panel = app.tuning
    start = app.state.params
    bad = Params().update({"background.min_area_px": 20_000, "background.min_raised_area_px": 0})
    app.state.set_params(bad)
    settle(app)
    panel.trials.value = 4
    panel.space.value = "background.min_area_px"
    press(panel.run)
    settle(app)
    job = panel.job
    assert isinstance(job, Tune) and job.done and not job.error, job and job.error
    assert job.space == ["background.min_area_px"]
    res = job.result
    assert set(res.best_params.diff(bad)) == {"background.min_area_px"}
    assert res.best_value > res.start_value + 0.3
    for key, why in (("relabel.nope", "unknown parameter"), ("background.n_mixtures", "fixed")):
        panel.space.value = key
        press(panel.run)
        assert f"'{key}'" in app.state.message and why in app.state.message
    assert panel.job is job  # nothing new started
    panel.space.value = ""
    app.state.set_params(start)
    settle(app)


def test_tuning_runs_beside_the_view_and_cancels(scanned) -> None:
    app = scanned
    panel = app.tuning
    panel.trials.value = 200
    press(panel.run)
    job = next(j for j in app.state._jobs if isinstance(j, Tune))  # submitted by the press
    deadline = time.monotonic() + 30
    while job.count < 1 and time.monotonic() < deadline:  # the study is running
        time.sleep(0.02)
    assert job.count >= 1 and job._thread is not None
    frame = 10 if app.state.view().frame != 10 else 11
    app.nav.frame.value = frame
    assert app.worker.wait_rendered(timeout=30)
    assert app.worker.rendered.view.frame == frame  # rendered while the study runs
    assert not job.done
    press(panel.cancel)
    assert app.worker.wait_idle(60)
    job._thread.join(60)
    assert job.cancelled and job.result is None and job.count < 200
