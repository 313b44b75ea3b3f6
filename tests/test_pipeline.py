from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.background import fit_gmm
from wastseg.cache import StageCache, stage_key
from wastseg.errors import BackgroundError
from wastseg.params import PAPER_PRESET, Params
from wastseg.pipeline import LAYERS, STAGE_NAMES, STAGES, frame_key, run
from wastseg.types import Frame, Intrinsics

H, W = 120, 160
K = Intrinsics.default_for(W, H)
BELT_M = 1.2
DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def _rgb(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(110 + rng.normal(0, 4, (H, W, 3)), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(5)
    frames = [
        Frame(_rgb(i), (BELT_M + rng.normal(0, 0.0005, (H, W))).astype(np.float32), K, i)
        for i in range(8)
    ]
    return fit_gmm(frames, Params().background)


def box_frame(boxes, key: str = "", seed: int = 0) -> Frame:
    """Boxes ``(y0, y1, x0, x1, height_m)`` on a flat belt 1.2 m from the camera."""
    rng = np.random.default_rng(seed)
    d = np.full((H, W), BELT_M, np.float32)
    for y0, y1, x0, x1, h in boxes:
        d[y0:y1, x0:x1] = BELT_M - h
    d = (d + rng.normal(0, 0.0005, d.shape)).astype(np.float32)
    return Frame(_rgb(seed), d, K, 0, key)


TWO = [(30, 90, 20, 80, 0.05), (30, 90, 80, 140, 0.08)]
ONE = [(30, 90, 40, 120, 0.06)]
THREE = [(40, 80, 10, 55, 0.04), (40, 80, 55, 100, 0.07), (40, 80, 100, 145, 0.05)]


@pytest.mark.parametrize("preset", ["default", "paper"])
@pytest.mark.parametrize(("boxes", "n"), [(ONE, 1), (TWO, 2), (THREE, 3)], ids=["1", "2", "3"])
def test_touching_boxes_become_one_instance_each(model, preset, boxes, n) -> None:
    r = run(box_frame(boxes), model, Params.preset(preset))
    assert r.labels.max() == n and len(r.objects) == n
    assert r.layers["local_masks"].max() == 1  # the foreground joined them: our stages split
    for y0, y1, x0, x1, _ in boxes:  # each box is (mostly) one label
        inner = r.labels[y0 + 4 : y1 - 4, x0 + 4 : x1 - 4]
        assert np.bincount(inner.ravel()).max() > 0.97 * inner.size


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_a_frame_marking_invalid_depth_otherwise_segments_as_with_0(model, bad) -> None:
    """A 32FC1 image decoded by the caller marks invalid pixels with NaN: the frame stores
    them as 0, and the whole pipeline gives what it gives with 0 there (with NaN the depth
    edges once stopped on a division by zero)."""
    f = box_frame(TWO)
    z = np.array(f.depth)
    z[40:50, 30:40] = 0.0  # a dropout on one box, and a border without depth
    z[:, :4] = 0.0
    odd = np.where(z > 0, z, np.float32(bad)).astype(np.float32)
    g = Frame(f.rgb, odd, K, 0, "marked")
    np.testing.assert_array_equal(g.depth, z)
    assert np.isnan(odd).any() or np.isinf(odd).any() or (odd < 0).any()  # theirs is left alone
    a = run(Frame(f.rgb, z, K, 0, "zero"), model)
    b = run(g, model)
    for name in a.layers:
        np.testing.assert_array_equal(a.layers[name], b.layers[name], err_msg=name)
    assert [o.grasp_px for o in a.objects] == [o.grasp_px for o in b.objects]


def test_result_layers_regions_and_timings(model) -> None:
    r = run(box_frame(TWO), model)
    assert set(r.layers) == set(LAYERS)
    for name, a in r.layers.items():
        assert a.shape == (H, W) and not a.flags.writeable, name
    assert r.layers["foreground"].dtype == bool and r.labels.dtype == np.int32
    assert r.ran == STAGE_NAMES and set(r.timings_ms) == {*STAGE_NAMES, "total"}
    (region,) = [g for g in r.regions if g.accepted]
    assert region.reason.startswith("accepted: S=") and region.split
    assert np.all(r.layers["borderline"][r.layers["ambiguous"]] >= 0)
    assert {o.id for o in r.objects} == {1, 2}
    with pytest.raises(ValueError, match="read-only"):  # cached results cannot be corrupted
        r.superpixels.labels[0, 0] = 1
    with pytest.raises(ValueError, match="read-only"):
        r.layers["bodies"][0, 0] = 1


def _check_invariants(r) -> None:
    labels, fg = r.labels, r.layers["foreground"]
    ids = np.unique(labels[labels > 0])
    assert ids.tolist() == list(range(1, len(ids) + 1))  # consecutive
    assert not labels[~fg].any()  # nothing outside the foreground
    assert (labels[fg] > 0).all()  # every foreground pixel labelled
    assert [o.id for o in r.objects] == ids.tolist()


@settings(max_examples=12, deadline=None)
@given(
    boxes=st.lists(
        st.tuples(
            st.integers(5, 80),
            st.integers(5, 120),
            st.integers(8, 40),
            st.integers(8, 40),
            st.floats(0.02, 0.1),
        ),
        min_size=1,
        max_size=4,
    ),
    seed=st.integers(0, 3),
)
def test_invariants_and_determinism(model, boxes, seed) -> None:
    frame = box_frame([(y, y + h, x, x + w, z) for y, x, h, w, z in boxes], seed=seed)
    a, b = run(frame, model), run(frame, model)
    _check_invariants(a)
    for name in LAYERS:
        assert np.array_equal(a.layers[name], b.layers[name], equal_nan=True), name


def test_cache_gives_identical_results_and_reruns_only_downstream(model) -> None:
    frame = box_frame(THREE, key="three-boxes")
    plain = run(frame, model)
    cache = StageCache()
    first = run(frame, model, cache=cache)
    assert first.ran == STAGE_NAMES
    again = run(frame, model, cache=cache)
    assert again.ran == () and again.timings_ms["relabel"] == 0.0
    for name in LAYERS:
        assert np.array_equal(plain.layers[name], first.layers[name], equal_nan=True), name
        assert np.array_equal(plain.layers[name], again.layers[name], equal_nan=True), name
    assert plain.regions == again.regions
    assert [o.bbox for o in plain.objects] == [o.bbox for o in again.objects]
    p = Params().replace("relabel.w_lab", 1.0)
    moved = run(frame, model, p, cache=cache)
    assert moved.ran == ("relabel", "refine", "objects")
    assert np.array_equal(moved.labels, run(frame, model, p).labels)
    edges = run(frame, model, p.replace("edges.step_mm", 20.0), cache=cache)
    assert edges.ran == ("depth_edges", "inner_edges", "ambiguous", "relabel", "refine", "objects")


def test_cache_keys_follow_the_frame_and_the_model(model) -> None:
    cache = StageCache()
    run(box_frame(TWO, key="a"), model, cache=cache)
    other = run(box_frame(ONE, key="b"), model, cache=cache)
    assert other.ran == STAGE_NAMES
    unkeyed = box_frame(TWO)
    assert frame_key(unkeyed).startswith("sha1:") and frame_key(unkeyed) == frame_key(
        box_frame(TWO)
    )
    assert frame_key(box_frame(TWO, seed=1)) != frame_key(unkeyed)


def test_stage_table_is_consistent() -> None:
    seen = {"frame", "model"}
    for st_ in STAGES:
        assert set(st_.inputs) <= seen, st_.name
        assert st_.params is None or hasattr(Params(), st_.params)
        seen |= set(st_.outputs)
    assert set(LAYERS) <= seen and {"regions", "objects", "sp"} <= seen
    assert stage_key("a", 1, ("x",)) != stage_key("a", 2, ("x",)) != stage_key("a", 1, ("y",))


def test_paper_preset_is_the_paper() -> None:
    paper = Params.preset("paper")
    assert paper.edges.method == "sobel" and not paper.edges.normal_edges
    assert not paper.ambiguous.shrink and paper.relabel.new_body_px == 0
    assert paper.ambiguous.max_expansions == 4 and paper.ambiguous.min_part_superpixels == 7
    assert paper.ambiguous.score_threshold == 0.4 and paper.ambiguous.score_form == "exponent"
    assert (paper.relabel.w_lab, paper.relabel.w_depth, paper.relabel.w_xy) == (4.0, 3.0, 3.0)
    assert all(Params().get(k) != v for k, v in PAPER_PRESET.items())  # each key a departure


def test_errors(model) -> None:
    frame = box_frame(ONE)
    with pytest.raises(TypeError, match="`frame` must be a Frame"):
        run(frame.depth, model)
    with pytest.raises(TypeError, match="`params` must be Params"):
        run(frame, model, Params().slic)
    with pytest.raises(TypeError, match="`cache` must be a StageCache"):
        run(frame, model, cache={})
    with pytest.raises(TypeError, match="`model` must have a string `key`"):
        run(frame, object())
    small = Frame(np.zeros((60, 80, 3), np.uint8), np.ones((60, 80), np.float32),
                  Intrinsics.default_for(80, 60), 0)  # fmt: skip
    with pytest.raises(BackgroundError, match="does not match the background model"):
        run(small, model)
    with pytest.raises(BackgroundError, match="needs a trained GmmModel"):
        run(frame, None)
    with pytest.raises(ValueError, match="`max_entries` must be at least 1"):
        StageCache(0)


def test_stage_cache_is_a_bounded_lru() -> None:
    c = StageCache(max_entries=2)
    c.put("a", 1)
    c.put("b", 2)
    assert c.get("a") == 1
    c.put("c", 3)
    assert "b" not in c and "a" in c and len(c) == 2 and c.get("zzz", None) is None
    assert (c.hits, c.misses) == (1, 1)
    c.clear()
    assert len(c) == 0


def test_real_kinect_scene_plane_mode() -> None:
    root = DATA / "mosd-learn"
    if not (root / "meta.json").exists():
        pytest.skip(f"real mOSD scenes not found at {root} (../shared/data is not in this clone)")
    import cv2

    meta = json.loads((root / "meta.json").read_text())["learn0"]
    bgr = cv2.imread(str(root / "learn0_rgb.png"), cv2.IMREAD_COLOR)
    depth_mm = cv2.imread(str(root / "learn0_depth.png"), cv2.IMREAD_UNCHANGED)
    k = Intrinsics(meta["fx"], meta["fy"], meta["cx"], meta["cy"], 640, 480)
    frame = Frame(bgr[..., ::-1].copy(), (depth_mm / 1000.0).astype(np.float32), k, 0, "mosd0")
    r = run(frame, None, Params().replace("background.mode", "plane"))
    _check_invariants(r)
    assert 1 <= r.labels.max() <= 3 * meta["n_objects"]


def test_an_empty_belt_has_no_objects(model) -> None:
    r = run(box_frame([]), model)
    assert not r.labels.any() and r.objects == () and r.regions == ()
    assert r.superpixels.n == 0 and not r.layers["depth_edges"].any()
