"""wastseg.synth: determinism, ground truth, scene kinds, sensor model, and the CLI."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.cli import main
from wastseg.synth import (
    FPS,
    SynthConfig,
    generate,
    geometry,
    placement,
    render_frame,
    render_scene,
)
from wastseg.synth.belt import belt_surface
from wastseg.synth.fields import noise_volume
from wastseg.synth.scene import frame_rng
from wastseg.synth.sensor import projector_shadow
from wastseg.types import CLASSES, NS_PER_S

C = SynthConfig()
SEED = 11
N_SCENES = 4
#: 1 cm on the belt, in pixels (fx * 0.01 m / 1.2 m = 4.75 px).
CM_PX = int(round(C.fx * 0.01 / C.camera_height))


@pytest.fixture(scope="module")
def simple():
    return [render_frame("simple", i, SEED) for i in range(N_SCENES)]


@pytest.fixture(scope="module")
def complex_():
    return [render_scene("complex", i, SEED, C) for i in range(N_SCENES)]


@pytest.fixture(scope="module")
def belt():
    return [render_frame("belt", i, SEED) for i in range(2)]


# -- determinism -------------------------------------------------------------------------------


def test_same_seed_same_arrays(simple):
    frame, gt = render_frame("simple", 1, SEED)
    ref_frame, ref_gt = simple[1]
    np.testing.assert_array_equal(frame.rgb, ref_frame.rgb)
    np.testing.assert_array_equal(frame.depth, ref_frame.depth)
    np.testing.assert_array_equal(gt.labels, ref_gt.labels)
    assert gt.classes == ref_gt.classes
    assert frame.key == ref_frame.key and frame.timestamp_ns == ref_frame.timestamp_ns


def test_other_seed_other_arrays(simple):
    frame, gt = render_frame("simple", 1, SEED + 1)
    ref_frame, ref_gt = simple[1]
    assert not np.array_equal(frame.depth, ref_frame.depth)
    assert not np.array_equal(frame.rgb, ref_frame.rgb)
    assert frame.key != ref_frame.key


def test_frame_depends_on_index_not_on_order():
    """Frame i of a stream equals render_frame(kind, i, seed): nothing carries over."""
    frames = list(generate(2, "mixed", SEED, belt_frames=1))
    kinds = [gt.scene_kind for _, gt in frames]
    assert kinds == ["belt", "simple", "complex"]
    frame, _ = render_frame("complex", 2, SEED)
    np.testing.assert_array_equal(frames[2][0].depth, frame.depth)
    times = [f.timestamp_ns for f, _ in frames]
    assert times == [C.t0_ns + i * NS_PER_S // FPS for i in range(3)]


# -- ground truth --------------------------------------------------------------------------------


def test_ids_consecutive_and_classified(simple):
    from wastseg.synth import ground_truth

    gts = [gt for _, gt in simple]
    gts += [ground_truth(render_scene("complex", 0, SEED, C), "complex")]
    for gt in gts:
        assert gt.labels.dtype == np.uint16
        assert gt.ids == list(range(1, len(gt.ids) + 1))
        assert sorted(gt.classes) == gt.ids
        assert set(gt.classes.values()) <= set(CLASSES[:3])
        assert gt.ids, "every scene has at least one visible object"


def test_labels_follow_geometry_even_where_depth_is_invalid(complex_):
    r = complex_[0]
    on_objects = r.surface >= 0
    invalid = r.depth == 0
    # some object pixels have no depth (edges, patches) and are still labelled
    assert np.any(on_objects & invalid)


def test_simple_scenes_isolated(simple):
    """Dilating every object's mask by 1 cm never makes two of them overlap (gap >= 2 cm)."""
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * CM_PX + 1,) * 2)
    for _, gt in simple:
        assert 2 <= len(gt.ids) <= C.simple_count[1]
        cover = np.zeros(gt.labels.shape, np.int32)
        for i in gt.ids:
            cover += cv2.dilate((gt.labels == i).astype(np.uint8), disk)
        assert cover.max() == 1


def _touching_pairs(labels: np.ndarray) -> set[tuple[int, int]]:
    pairs = set()
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = labels[max(dy, 0) :, max(dx, 0) : labels.shape[1] + min(dx, 0)]
        b = labels[: labels.shape[0] - dy, max(-dx, 0) : labels.shape[1] - max(dx, 0)]
        m = (a != b) & (a > 0) & (b > 0)
        pairs |= {(int(min(p, q)), int(max(p, q))) for p, q in zip(a[m], b[m], strict=True)}
    return pairs


def test_complex_scenes_touch_and_stack(complex_):
    from wastseg.synth import ground_truth

    n_touching, n_stacked, n_lifted = 0, 0, 0
    for r in complex_:
        gt = ground_truth(r, "complex")
        assert C.complex_count[0] - 1 <= len(gt.ids) <= C.complex_count[1]
        n_touching += len(_touching_pairs(np.asarray(gt.labels)))
        n_stacked += sum(bool(o.resting_on) for o in r.objects)
        for o in r.objects:  # resting on others only: its lowest point is off the belt
            low = (o.mesh.vertices @ o.rotation.T + o.translation)[:, 2].min()
            n_lifted += bool(o.resting_on) and low > 0.01
    assert n_touching >= 2 * len(complex_)
    assert n_stacked >= len(complex_)
    assert n_lifted >= 1


def test_flush_bricks_occur():
    """Complex scenes lay bricks side by side with (almost) no depth step between their tops."""
    found = False
    for i in range(8):
        r = render_scene("complex", i, 5, C)
        for o in r.objects:
            for k in o.touching:
                other = r.objects[k]
                if o.cls == other.cls == "brick" and not o.resting_on and not other.resting_on:
                    tops = [
                        (b.mesh.vertices @ b.rotation.T + b.translation)[:, 2].max()
                        for b in (o, other)
                    ]
                    found |= abs(tops[0] - tops[1]) < 0.01
        if found:
            break
    assert found


# -- belt and sensor -------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [2863, 3372])
def test_a_chip_never_flattens_a_brick(seed):
    # with these generators the noisy normal of one chip turned away from its corner, and the
    # cut moved every vertex onto one plane: a zero-volume brick that stopped `wastseg synth`
    vol = noise_volume(np.random.default_rng(0))
    dims = np.array([0.22, 0.105, 0.065])
    mesh = geometry.make_brick(np.random.default_rng(seed), dims, bool(seed % 2), vol)
    volume, _ = geometry.volume_and_centroid(mesh)
    assert volume > 0.2 * np.prod(dims)
    assert (np.ptp(mesh.vertices, axis=0) > 0.5 * dims * [0.42, 1, 1]).all()


@pytest.mark.parametrize(("seed", "index"), [(161803, 140), (3141, 40), (2718, 92)])
def test_the_scenes_that_flattened_a_brick_compose(seed, index):
    # these frames crashed the generator: a chip's plane below the whole brick (161803), or
    # 0.2 mm and 11 mm above its lowest point (3141, 2718: slivers of zero or negative volume)
    c = SynthConfig()
    objects, _ = placement.compose(
        "complex", frame_rng("complex", index, seed), c, belt_surface(seed, c).volume
    )
    assert objects
    for o in objects:
        if o.cls == "brick":
            vol, _ = geometry.volume_and_centroid(o.mesh)
            assert vol > 0.15 * np.prod(c.brick_size)


def test_belt_frames_empty_at_camera_height(belt):
    for frame, gt in belt:
        assert gt.scene_kind == "belt" and gt.classes == {} and not gt.labels.any()
        centre = frame.depth[140:340, 220:420]
        assert abs(float(np.median(centre[centre > 0])) - C.camera_height) < 0.01


def test_belt_vibrates_between_frames(belt):
    (a, _), (b, _) = belt
    va, vb = a.depth[100:380, 100:540], b.depth[100:380, 100:540]
    both = (va > 0) & (vb > 0)
    assert 0.0 < np.abs(va[both] - vb[both]).mean() < 0.01


def test_depth_quantised(belt):
    d = belt[0][0].depth
    v = d[d > 0]
    mm = v * 1000.0
    np.testing.assert_allclose(mm, np.round(mm), atol=1e-3)  # 1 mm grid
    centre = d[200:280, 280:360]
    levels = np.unique(np.round(centre[centre > 0] * 1000).astype(int))
    # disparity steps of 1/8 px are ~4 mm at 1.2 m: no two levels 1-2 mm apart
    assert len(levels) >= 2 and np.diff(levels).min() >= 3


def test_invalid_pixels_and_shadow_side(complex_):
    """Projector at +x: belt pixels just left of an object are shadowed, just right of it not."""
    left_inv, right_inv = [], []
    for r in complex_:
        assert 0.001 < np.mean(r.depth == 0) < 0.2
        obj = r.surface >= 0
        tall = (C.camera_height - r.depth_true) > 0.04
        belt = r.surface == -1
        for dx, out in ((1, left_inv), (-1, right_inv)):
            # belt pixel whose neighbour dx to the right (left) is a tall object pixel
            nb = np.zeros_like(obj)
            if dx > 0:
                nb[:, :-1] = obj[:, 1:] & tall[:, 1:]
            else:
                nb[:, 1:] = obj[:, :-1] & tall[:, :-1]
            out.append(r.depth[belt & nb] == 0)
    left, right = np.concatenate(left_inv).mean(), np.concatenate(right_inv).mean()
    assert left > 0.8 and right < 0.5 * left


def test_projector_shadow_known_answer():
    """A box 4.5 px of disparity above a plane shadows the 4 px left of it."""
    disp = np.full((3, 60), 35.0)
    disp[:, 30:40] = 39.5
    sh = projector_shadow(disp)
    assert np.array_equal(np.nonzero(sh[1])[0], np.arange(26, 30))
    assert not projector_shadow(np.full((3, 60), 35.0)).any()


@settings(max_examples=40, deadline=None)
@given(
    left=st.integers(5, 40),
    width=st.integers(1, 15),
    step=st.floats(0.3, 8.0),
    base=st.floats(20.0, 60.0),
)
def test_projector_shadow_width(left, width, step, base):
    """Pixels left of a raised box whose projector ray passes above the box's corner (farther
    than the 0.05 px slack) are shadowed; nothing else is."""
    disp = np.full((1, 64), base)
    disp[:, left : left + width] = base + step
    sh = projector_shadow(disp)[0]
    expect = np.zeros(64, bool)
    n = int(np.ceil(step - 0.05)) - 1 if step > 0.05 else 0
    expect[max(left - n, 0) : left] = True
    assert np.array_equal(sh, expect)


# -- errors ----------------------------------------------------------------------------------------


def test_bad_arguments():
    with pytest.raises(ValueError, match="`kind` must be one of"):
        render_frame("rubble", 0, 1)
    with pytest.raises(ValueError, match="`index` must be an integer >= 0"):
        render_frame("belt", -1, 1)
    with pytest.raises(ValueError, match="`seed` must be an integer >= 0"):
        render_frame("belt", 0, 1.5)
    with pytest.raises(ValueError, match="`kind` must be one of"):
        generate(1, "belt", 1)
    with pytest.raises(ValueError, match="`belt_frames` must be an integer >= 0"):
        generate(1, "simple", 1, belt_frames=-2)
    with pytest.raises(ValueError, match="SynthConfig.baseline must be non-negative"):
        SynthConfig(baseline=-0.1)
    with pytest.raises(ValueError, match="SynthConfig.camera_height must be positive"):
        SynthConfig(camera_height=0.0)
    with pytest.raises(ValueError, match="SynthConfig.subpixel must be >= 1"):
        SynthConfig(subpixel=0)
    with pytest.raises(ValueError, match="SynthConfig.class_weights must not all be 0"):
        SynthConfig(class_weights=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="SynthConfig.simple_count must satisfy"):
        SynthConfig(simple_count=(5, 2))


# -- CLI -------------------------------------------------------------------------------------------


def test_cli_writes_recordings(tmp_path, capsys):
    out, belt_out = tmp_path / "s.mcap", tmp_path / "belt.mcap"
    argv = ["synth", str(out), "--frames", "2", "--kind", "mixed", "--seed", "3"]
    argv += ["--belt-frames", "1", "--belt-out", str(belt_out), "--compression", "lz4"]
    assert main(argv) == 0
    assert capsys.readouterr().err == ""  # no progress bar when stderr is not a terminal
    assert out.stat().st_size > 0 and belt_out.stat().st_size > 0
    if importlib.util.find_spec("wastseg.io.recording") is None:
        pytest.skip("wastseg.io.recording (the reader) is not in this checkout yet")
    from wastseg.io.recording import open_recording

    expected = list(generate(2, "mixed", 3, belt_frames=1))
    with open_recording(belt_out) as rec:
        assert len(rec) == 1
        assert rec.ground_truth(0).scene_kind == "belt"
        np.testing.assert_array_equal(rec[0].depth, expected[0][0].depth)
    with open_recording(out) as rec:
        assert len(rec) == 2
        assert rec.intrinsics == C.intrinsics
        for i in range(2):
            frame, gt = expected[1 + i]
            got, got_gt = rec[i], rec.ground_truth(i)
            assert got.timestamp_ns == frame.timestamp_ns
            np.testing.assert_array_equal(got.depth, frame.depth)  # 16UC1 mm is exact
            np.testing.assert_array_equal(got_gt.labels, gt.labels)
            assert got_gt.classes == gt.classes and got_gt.scene_kind == gt.scene_kind
            # JPEG colour: close, not exact
            assert np.abs(got.rgb.astype(int) - frame.rgb).mean() < 4


def test_cli_errors(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "a.mcap"), "--frames", "-1"]) == 2
    assert "--frames must be >= 0" in capsys.readouterr().err
    a = tmp_path / "a.mcap"
    assert main(["synth", str(a), "--frames", "0", "--belt-out", str(a)]) == 2
    assert "--belt-out must name a different file" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "no" / "a.mcap"), "--frames", "0"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_config_file_overrides_fields(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("camera_height = 1.3\nfx = 555\nsubpixel = 4\ndust = [0.6, 0.8]\n")
    c = SynthConfig.load(path)
    assert (c.camera_height, c.fx, c.subpixel, c.dust) == (1.3, 555.0, 4, (0.6, 0.8))
    assert isinstance(c.fx, float) and c.fy == SynthConfig().fy
    assert c.digest() != SynthConfig().digest()


@pytest.mark.parametrize(("name", "height"), [("other_sensor", 1.3), ("coarse_sensor", 1.4)])
def test_the_shipped_sensor_configs_load(name, height):
    path = Path(__file__).resolve().parents[2] / "docs" / "synth" / f"{name}.toml"
    c = SynthConfig.load(path)
    assert c.camera_height == height and c.noise_white_px > SynthConfig().noise_white_px


_SWEEP = Path(__file__).resolve().parents[2] / "docs" / "synth" / "sweep"


@pytest.mark.parametrize("path", sorted(_SWEEP.glob("*.toml")), ids=lambda p: p.stem)
def test_the_robustness_sweeps_configs_each_change_the_default_scene(path):
    c = SynthConfig.load(path)
    changed = {
        f.name
        for f in dataclasses.fields(SynthConfig)
        if getattr(c, f.name) != getattr(SynthConfig(), f.name)
    }
    # one physical change each (a few fields of one kind), on the default camera
    assert 1 <= len(changed) <= 3 and not changed & {"width", "height", "fx", "fy"}, changed


def test_the_robustness_sweep_ships_its_eight_configs():
    # (the test above would pass on an empty folder)
    assert len(list(_SWEEP.glob("*.toml"))) == 8


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("camera_hieght = 1.3", "unknown synthetic-scene setting 'camera_hieght'"),
        ("width = 640.5", "width must be an integer"),
        ("fx = 'wide'", "fx must be a number"),
        ("dust = [0.5]", "dust must be a list of 2 numbers"),
        ("fx = -3.0", "SynthConfig.fx must be non-negative"),
        ("fx = ", "not valid TOML"),
    ],
)
def test_config_file_errors_name_the_file_and_key(tmp_path, text, message):
    from wastseg.errors import WastsegError

    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(WastsegError, match=message) as info:
        SynthConfig.load(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_cli_config_option(tmp_path, capsys):
    cfg, out = tmp_path / "s.toml", tmp_path / "s.mcap"
    cfg.write_text("fx = 500.0\nfy = 500.0\n")
    assert main(["synth", str(out), "--frames", "1", "--kind", "simple", "--config", str(cfg)]) == 0
    from wastseg.io.recording import open_recording

    with open_recording(out) as rec:
        assert rec.intrinsics.fx == 500.0
        expected = render_frame("simple", 0, 0, SynthConfig(fx=500.0, fy=500.0))[0]
        np.testing.assert_array_equal(rec[0].depth, expected.depth)
    assert main(["synth", str(out), "--frames", "1", "--config", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err
    assert "none.toml: cannot read" in err and err.count("\n") == 1


def test_cli_progress_bar_only_on_a_terminal(tmp_path):
    """With stderr on a real pseudo-terminal the CLI draws a progress bar."""
    import os
    import pty
    import subprocess
    import sys

    master, slave = pty.openpty()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "wastseg", "synth", str(tmp_path / "p.mcap"), "--frames", "1"],
            stderr=slave,
            stdout=subprocess.DEVNULL,
            timeout=120,
            check=False,
        )
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO once the terminal is drained
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
    assert proc.returncode == 0
    assert b"synth [" in b"".join(chunks) and b"1/1" in b"".join(chunks)
