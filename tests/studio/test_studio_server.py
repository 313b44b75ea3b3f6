"""Server-side tests: a real ViserServer, driven through its GUI handles (as a browser would)."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

from studio.jobs import Job
from studio.panels import fmt, inspector, navigation
from studio.panels.params import MAX_SLIDER_STEPS, NOTHING, _uploaded
from studio.state import View
from wastseg import viz
from wastseg.background import GmmModel
from wastseg.metrics import by_size
from wastseg.params import PAPER_PRESET, Params
from wastseg.pipeline import STAGE_NAMES

SCENE = 9  # a complex scene of the small recording (8 belt frames, then 4 scenes)


def press(button) -> None:
    """Click a button server-side: viser runs its callbacks when its value is set."""
    button.value = True


def settle(app) -> None:
    assert app.worker.wait_rendered(timeout=60), "no render"
    assert not app.worker.errors, app.worker.errors


def goto(app, i: int) -> None:
    app.nav.frame.value = i
    settle(app)


@pytest.fixture
def fresh(app):
    """The shared app back at defaults, on the complex scene, default layers."""
    app.state.set_params(Params())
    app.state.set_playing(False)
    app.state._set(layers=View(0, 0, Params()).layers, colour="labels", boxes=True, grasps=True)
    goto(app, SCENE)
    assert app.worker.wait_idle(60)
    return app


def test_startup_learns_the_belt_and_shows_the_frame(fresh) -> None:
    app = fresh
    assert isinstance(app.state.model, GmmModel) and app.state.model.n_frames == 8
    r = app.worker.rendered
    assert r.result is not None and r.result.labels.max() >= 2
    # The organised cloud: one point per valid pixel, colours from the labels layer.
    n_valid = int((r.frame.depth > 0).sum())
    assert app.scene._pc.points.shape == (n_valid, 3)
    assert app.scene._pc.points.dtype == np.float16
    expected = app.scene.cloud.colours(viz.colour_layer("labels", r.frame, r.result))
    np.testing.assert_array_equal(app.scene._pc.colors, expected)
    assert app.scene._pc.point_shading == "flat"
    assert "objects" in app.status.content


def test_frame_change_reruns_every_stage_and_sends_points(fresh) -> None:
    app = fresh
    goto(app, SCENE + 2)
    st = app.worker.stats
    assert st.frame == SCENE + 2 and st.ran == STAGE_NAMES
    assert st.sent["points"] == 1 and st.sent["colours"] == 1 and st.sent["image:labels"] == 1
    assert "frame 11 (0 to 11)" in app.nav.info.content


def test_relabel_slider_reruns_relabel_refine_objects_and_sends_only_colours(fresh) -> None:
    app = fresh
    before = app.worker.rendered.result.labels
    points = app.scene._pc.points
    colours = app.scene._pc.colors.copy()
    app.params.controls["relabel.w_xy"].value = 0.0
    settle(app)
    st = app.worker.stats
    assert st.ran == ("relabel", "refine", "objects")
    assert "points" not in st.sent and st.sent["colours"] == 1 and st.sent["image:labels"] == 1
    after = app.worker.rendered.result.labels
    assert (after != before).sum() > 100  # the labels layer changed ...
    assert app.scene._pc.points is points  # ... the points were not touched or re-sent
    assert (app.scene._pc.colors != colours).any()
    assert "**relabel**" not in app.params.run_info.content  # stage names plain, times bold
    assert "| foreground | cached |" in app.params.run_info.content
    assert "| relabel | **" in app.params.run_info.content


def test_slic_slider_reruns_superpixels_and_what_follows(fresh) -> None:
    app = fresh
    app.params.controls["slic.compactness"].value = 25.0
    settle(app)
    assert app.worker.stats.ran == ("superpixels", "ambiguous", "relabel", "refine", "objects")


def test_params_panel_is_generated_from_the_specs(fresh) -> None:
    app = fresh
    specs = {s.key: s for s in Params.specs()}
    assert set(app.params.controls) == set(specs)
    for key, h in app.params.controls.items():
        s = specs[key]
        assert s.help in h.hint
        if s.type in (int, float):
            assert (h.min, h.max, h.step) == (s.min, s.max, s.step)
            if (s.max - s.min) / s.step <= MAX_SLIDER_STEPS:
                assert type(h).__name__ == "GuiSliderHandle", key
        if s.choices:
            assert tuple(h.options) == s.choices
    assert app.params.controls["background.min_height_mm"].label == "min_height_mm [mm]"


def test_reset_one_field_and_all(fresh) -> None:
    app = fresh
    app.params.controls["relabel.w_lab"].value = 2.0
    app.params.controls["refine.min_fragment_px"].value = 100
    settle(app)
    assert "`relabel.w_lab` | 4.0 | **2.0**" in app.params.diff.content
    assert set(app.params.reset_key.options) == {"relabel.w_lab", "refine.min_fragment_px"}
    app.params.reset_key.value = "relabel.w_lab"
    press(app.params.reset_one)
    settle(app)
    assert app.state.params.diff() == {"refine.min_fragment_px": (40, 100)}
    assert app.params.controls["relabel.w_lab"].value == 4.0  # the widget followed
    press(app.params.reset_all)
    settle(app)
    assert app.state.params == Params()
    assert tuple(app.params.reset_key.options) == (NOTHING,)
    assert app.params.controls["refine.min_fragment_px"].value == 40


def test_presets_are_saved_inside_the_workdir_and_bad_names_refused(fresh, workdir) -> None:
    app = fresh
    app.params.controls["relabel.w_depth"].value = 1.5
    for bad in ("../evil", "/tmp/evil", "a/b", ".hidden", "x" * 80, ""):
        app.params.preset_name.value = bad
        press(app.params.save)
        assert "not a valid name" in app.state.message, bad
    assert not list(workdir.parent.glob("evil*")) and not list(workdir.rglob("*.toml"))
    app.params.preset_name.value = "mine"
    press(app.params.save)
    path = workdir / "presets" / "mine.toml"
    assert Params.load(path) == app.state.params
    settle(app)
    assert "mine" in app.params.presets.options
    press(app.params.reset_all)
    app.params.presets.value = "mine"
    press(app.params.load)
    settle(app)
    assert app.state.params.relabel.w_depth == 1.5
    assert app.params.controls["relabel.w_depth"].value == 1.5
    app.params.presets.value = "paper"
    press(app.params.load)
    settle(app)
    assert app.state.params == Params.preset("paper")
    assert set(app.state.params.diff()) == set(PAPER_PRESET)


def test_uploaded_toml_becomes_params_and_bad_toml_a_message(fresh) -> None:
    app = fresh

    class Up:
        class target:  # noqa: N801 - the shape of viser's upload event
            class value:  # noqa: N801
                name, content = "up.toml", b"[relabel]\nw_lab = 7.5\n"

    text, name = _uploaded(Up)
    app.state.use_preset_text(text, name)
    settle(app)
    assert app.state.params.relabel.w_lab == 7.5
    from studio.panels import act

    act(app.state, app.state.use_preset_text, "[relabel]\nnope = 1\n", "bad.toml")
    assert "bad.toml: unknown key relabel.nope" in app.state.message
    assert app.state.params.relabel.w_lab == 7.5


def test_out_of_range_value_is_a_message_not_a_crash(fresh) -> None:
    app = fresh
    from studio.panels import act

    act(app.state, app.state.set_param, "relabel.w_lab", 99.0)
    assert "relabel.w_lab: 99.0 is outside the allowed range" in app.state.message
    assert app.state.params.relabel.w_lab == 4.0


def _object_pixel(app) -> tuple[int, int, int]:
    r = app.worker.rendered
    o = max(r.result.objects, key=lambda o: o.area_px)
    x, y = o.grasp_px
    assert r.result.labels[y, x] == o.id
    return x, y, o.id


def test_click_on_an_image_plane_reports_the_object(fresh) -> None:
    app = fresh
    x, y, oid = _object_pixel(app)
    target = app.scene.plane.world(x + 0.5, y + 0.5)
    origin = np.array([0.3, -0.2, -1.0])  # some camera position in front of the planes
    app.state.request_pick(origin, target - origin, on_image=True)
    settle(app)
    text = app.inspector.text.content
    assert f"**Pixel ({x}, {y})**" in text and f"| object | **{oid}** |" in text
    assert "| ground truth | " in text and "superpixel" in text
    press(app.inspector.clear_button)
    settle(app)
    assert app.inspector.text.content == inspector.HINT


def test_click_on_the_cloud_picks_the_nearest_point(fresh) -> None:
    app = fresh
    x, y, oid = _object_pixel(app)
    k = app.worker.rendered.frame.intrinsics
    ray = np.array([(x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0])
    app.state.request_pick(np.zeros(3), ray, on_image=False)
    settle(app)
    assert f"| object | **{oid}** |" in app.inspector.text.content
    assert app.worker.picks[-1] == (x, y)
    # A click into the void.
    app.state.request_pick(np.zeros(3), (0, -1.0, 0.0), on_image=False)
    settle(app)
    assert app.inspector.text.content.startswith("Nothing there")


def test_candidate_region_reported_with_score_expansions_and_reason(fresh) -> None:
    app = fresh
    r = app.worker.rendered.result
    region = next(c for c in r.regions if c.accepted)
    ys, xs = np.nonzero(r.layers["superpixels"] == region.initial[0])
    app.state.request_pick(np.zeros(3), app.scene.plane.world(xs[0] + 0.5, ys[0] + 0.5), True)
    settle(app)
    text = app.inspector.text.content
    assert f"candidate region {region.id}" in text and f"**{region.score:.2f}** accepted" in text
    assert region.reason in text


def test_2d_layers_toggle_with_opacity_and_ambiguous_scores(fresh) -> None:
    app = fresh
    app.layers.visible["inner_edges"].value = True
    settle(app)
    assert app.worker.stats.sent["image:inner_edges"] == 1
    handle = app.scene._images["inner_edges"]
    assert handle.visible
    app.layers.opacity["inner_edges"].value = 0.3
    settle(app)
    assert app.worker.stats.sent == {"image:inner_edges": 1}  # only that layer re-sent
    assert handle.image[..., 3].max() == round(255 * 0.3)
    app.layers.visible["inner_edges"].value = False
    settle(app)
    assert not handle.visible and not app.worker.stats.sent
    app.layers.visible["ambiguous"].value = True
    settle(app)
    n = len(viz.region_centres(app.worker.rendered.result.layers["superpixels"],
                               app.worker.rendered.result.regions))  # fmt: skip
    assert len(app.scene._score_labels) == n > 0
    # Every 2-D layer draws on this frame (GT exists).
    for name in viz.LAYERS_2D:
        app.layers.visible[name].value = True
    settle(app)
    assert set(app.scene._images) == set(viz.LAYERS_2D)
    assert all(app.scene._images[n].visible for n in viz.LAYERS_2D)


def test_colourings_boxes_grasps_and_point_size(fresh) -> None:
    app = fresh
    assert tuple(app.layers.colouring.options) == tuple(viz.TITLES[n] for n in viz.LAYERS_3D)
    for name in viz.LAYERS_3D:
        app.layers.colouring.value = viz.TITLES[name]
        settle(app)
        r = app.worker.rendered
        expected = app.scene.cloud.colours(viz.colour_layer(name, r.frame, r.result, r.gt))
        np.testing.assert_array_equal(app.scene._pc.colors, expected, err_msg=name)
    app.layers.point_size.value = 0.006
    settle(app)
    assert app.scene._pc.point_size == 0.006
    assert app.scene.scene.get_handle_by_name("/objects/boxes") is not None
    app.layers.boxes.value = False
    settle(app)
    assert app.scene.scene.get_handle_by_name("/objects/boxes") is None
    app.layers.stride.value = "2"
    settle(app)
    assert len(app.scene._pc.points) < (app.worker.rendered.frame.depth > 0).sum() / 3


def test_newest_request_wins_and_stale_views_are_never_rendered(fresh) -> None:
    app = fresh
    release = threading.Event()
    entered = threading.Event()

    class Block(Job):
        kind = "block"

        def step(self) -> None:
            entered.set()
            release.wait(30)
            self.done = True

    app.state.submit(Block(1, "block"))
    assert entered.wait(30)  # the worker is now inside the job
    n = len(app.worker.history)
    for i in (8, 10, 11, 8, 10):
        app.nav.frame.value = i
    release.set()
    settle(app)
    rendered = [s.frame for s in app.worker.history[n:]]
    assert rendered == [10]


def test_play_advances_at_the_rate_and_pause_stops(fresh) -> None:
    app = fresh
    app.nav.fps.value = 20.0
    press(app.nav.play)
    seen = set()
    end = time.monotonic() + 20
    while len(seen) < 3 and time.monotonic() < end:
        seen.add(app.worker.rendered.view.frame)
        time.sleep(0.02)
    assert app.nav.play.label == "Pause"
    press(app.nav.play)
    settle(app)
    assert len(seen) >= 3 and not app.state.playing
    assert app.nav.play.label == "Play"


def test_jump_to_time_and_buttons(fresh) -> None:
    app = fresh
    rec = app.state.source.rec
    app.nav.time.value = "0.3"  # frames are 1/30 s apart: frame 9
    press(app.nav.go)
    settle(app)
    assert app.state.view().frame == rec.index_at(int(rec.timestamps_ns[0]) + 300_000_000) == 9
    app.nav.time.value = str(int(rec.timestamps_ns[11]))
    press(app.nav.go)
    settle(app)
    assert app.nav.frame.value == 11
    press(app.nav.prev)
    settle(app)
    assert app.nav.frame.value == 10
    app.nav.time.value = "soon"
    press(app.nav.go)
    assert "'soon' is not a time" in app.state.message


def test_hotkeys_are_listed_and_act_on_the_state(fresh) -> None:
    app = fresh
    for key, label, _ in navigation.HOTKEYS:
        assert f"| `{key}` | {label} |" in app.nav.hotkeys.content
    assert [c.hotkey for c in app.nav.commands] == [k for k, _, _ in navigation.HOTKEYS]
    st = app.state
    navigation.HOTKEYS[0][2](st)
    assert st.view().frame == SCENE + 1
    navigation.HOTKEYS[4][2](st)
    assert st.view().frame == 0
    colour = st.view().colour
    navigation.HOTKEYS[7][2](st)
    assert st.view().colour != colour
    navigation.HOTKEYS[8][2](st)
    assert not st.view().layer("labels")[0]
    settle(app)


def test_ground_truth_metrics_next_to_the_frame(fresh) -> None:
    app = fresh
    m = app.worker.rendered.metrics
    assert m is not None and m.n_gt > 0
    assert "paper P (raw / clipped)" in app.metrics.frame.content
    assert f"| objects (GT / found) | {m.n_gt} / {m.n_pred} |" in app.metrics.frame.content


def test_apply_to_all_frames_with_progress_and_summary(fresh, monkeypatch) -> None:
    app = fresh
    jobs = []
    submit = app.state.submit
    monkeypatch.setattr(app.state, "submit", lambda job: (jobs.append(job), submit(job))[1])
    press(app.metrics.apply)
    assert app.worker.wait_idle(120)
    text = app.metrics.summary.content
    assert "All frames (done): 4 / 4" in text
    assert "| complex | 2 |" in text and "| simple | 2 |" in text and "| all | 4 |" in text
    (job,) = [j for j in jobs if j.kind == "apply"]
    # the paper means, and in a table of their own their bootstrap intervals: the library's
    row = next(line for line in text.splitlines() if line.startswith("| all | 4 |"))
    m = re.search(r"\| all \| 4 \| [-\d.]+ \| ([\d.]+) \|", row)
    assert m, row
    ci = job.summary(ci=True)["all"].ci
    lo, hi = ci["paper_clipped_objects"]
    assert lo <= float(m[1]) <= hi  # the clipped mean inside its interval
    assert "| scenes | P raw 95 % | clipped 95 % |" in text
    rlo, rhi = ci["paper_raw_objects"]
    assert (
        f"| all | [{fmt(rlo, digits=2)}, {fmt(rhi, digits=2)}] "
        f"| [{fmt(lo, digits=2)}, {fmt(hi, digits=2)}] |"
    ) in text
    assert "95 % intervals over resampled frames" in text
    # and the objects by size: the library's classes of the run's frames
    expected = by_size([r.metrics for r in job.rows if r.metrics is not None])
    assert sum(c.n_objects for c in expected) > 0
    sizes = text.split("**By object size**")[1]
    for c in expected:
        assert f"| {c.name} | {c.n_objects} | {fmt(c.paper_raw)} |" in sizes
    assert not app.metrics.progress.visible


def test_wait_idle_waits_for_the_finished_job_to_reach_the_panel(fresh, monkeypatch) -> None:
    # A job drops out of the queue the moment it finishes; its final state is published just
    # after. A slow panel update makes that window wide: idle must mean "published" too.
    app = fresh
    show = app.metrics.show_job

    def slow_show(job) -> None:
        if job.done:
            time.sleep(0.5)
        show(job)

    monkeypatch.setattr(app.metrics, "show_job", slow_show)
    press(app.metrics.apply)
    assert app.worker.wait_idle(120)
    assert "All frames (done): 4 / 4" in app.metrics.summary.content


def test_learn_save_and_load_the_belt_model(fresh, workdir) -> None:
    app = fresh
    v = app.state.view().model_version
    press(app.background.learn)
    assert app.worker.wait_idle(120)
    assert app.state.view().model_version == v + 1
    assert "8 frames" in app.background.info.content
    app.background.name.value = "../../x"
    press(app.background.save)
    assert "not a valid name" in app.state.message
    app.background.name.value = "belt1"
    press(app.background.save)
    assert app.worker.wait_idle(60)
    path = workdir / "models" / "belt1.npz"
    assert path.is_file() and GmmModel.load(path).key == app.state.model.key
    settle(app)
    assert "belt1" in app.background.models.options
    press(app.background.plane)
    settle(app)
    assert app.state.params.background.mode == "plane" and app.worker.rendered.result
    app.background.models.value = "belt1"
    press(app.background.load)
    assert app.worker.wait_idle(60)
    assert app.state.params.background.mode == "gmm"
    assert app.state.model_source == "belt1.npz"
    app.background.surface.value = True
    settle(app)
    assert app.scene.scene.get_handle_by_name("/background/surface") is not None
    app.background.surface.value = False
    settle(app)


def test_several_recordings_open_at_once(
    make_app, small_recording, second_recording, workdir, tmp_path
) -> None:
    args = [str(small_recording), str(second_recording), "--workdir", str(workdir)]
    app = make_app([*args, "--annotate", str(tmp_path)])
    assert tuple(app.nav.recording.options) == ("small.mcap", "second.mcap")
    app.nav.frame.value = 5
    settle(app)
    app.nav.recording.value = "second.mcap"
    settle(app)
    assert app.state.view().source == 1 and app.state.view().frame == 0
    assert app.nav.frame.value == 0
    assert "**second.mcap** frame 0 (0 to 11)" in app.nav.info.content


def test_gmm_mode_without_a_model_says_what_to_do(
    make_app, small_recording, workdir, tmp_path
) -> None:
    args = [str(small_recording), "--background", "plane", "--workdir", str(workdir)]
    app = make_app([*args, "--annotate", str(tmp_path)])
    assert app.state.model is None and app.worker.rendered.result is not None
    app.params.controls["background.mode"].value = "gmm"
    settle(app)
    assert app.worker.rendered.result is None  # the frame shows, unsegmented
    assert "no belt model yet" in app.status.content
    assert app.scene._pc is not None and "image:rgb" not in app.worker.stats.sent
    press(app.background.learn)
    assert app.worker.wait_idle(120)
    assert app.worker.rendered.result is not None and "no belt model" not in app.status.content
