"""Round trips through temporary MCAP files: RecordingWriter -> open_recording."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from wastseg.errors import RecordingError, RecordingWarning
from wastseg.io import RecordingWriter, Topics, open_recording, write_recording
from wastseg.types import Frame, GroundTruth, Intrinsics

LOSSLESS = ["png", "rgb8", "bgr8", "rgba8", "bgra8"]


def _counts(path) -> dict[str, int]:  # noqa: ANN001
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {c.topic: s.statistics.channel_message_counts.get(c.id, 0) for c in s.channels.values()}


@pytest.mark.parametrize("family", ["foxglove", "ros2"])
@pytest.mark.parametrize("color_format", [*LOSSLESS, "jpeg"])
@pytest.mark.parametrize("depth_encoding", ["16UC1", "mono16", "32FC1"])
def test_round_trip_exact(tmp_path, rh, frames, family, color_format, depth_encoding):
    path = write_recording(
        tmp_path / "a.mcap",
        frames,
        family=family,
        color_format=color_format,
        depth_encoding=depth_encoding,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)  # a clean file warns about nothing
        rec = open_recording(path)
    with rec:
        assert len(rec) == len(frames)
        assert rec.warnings == []
        np.testing.assert_array_equal(rec.timestamps_ns, [f.timestamp_ns for f in frames])
        assert rec.intrinsics == rh.K
        got = list(rec.frames())
        assert len(got) == len(frames)
        for i, (a, b) in enumerate(zip(got, frames, strict=True)):
            np.testing.assert_array_equal(a.depth, b.depth)
            assert a.depth[0, 0] == 0.0
            if color_format == "jpeg":
                assert np.abs(a.rgb.astype(int) - b.rgb).mean() < 4
            else:
                np.testing.assert_array_equal(a.rgb, b.rgb)
            assert a.intrinsics == b.intrinsics
            assert a.timestamp_ns == b.timestamp_ns
            assert a.key == f"{path.resolve()}#{i}"
            assert a.rgb.dtype == np.uint8 and a.depth.dtype == np.float32
        # random access gives the same frame as sequential reading
        np.testing.assert_array_equal(rec[3].rgb, got[3].rgb)
        np.testing.assert_array_equal(rec[-1].depth, got[-1].depth)
        assert rec.has_ground_truth is False
        assert rec.ground_truth(0) is None
        assert rec.scene_kinds == [None] * len(frames)


@pytest.mark.parametrize("family", ["foxglove", "ros2"])
def test_ground_truth_round_trip(tmp_path, rh, family):
    items = [(rh.make_frame(i), rh.make_gt(i)) for i in range(7)]
    path = write_recording(tmp_path / "gt.mcap", items, family=family, color_format="png")
    with open_recording(path) as rec:
        assert rec.has_ground_truth
        for i, (_, gt) in enumerate(items):
            got = rec.ground_truth(i)
            np.testing.assert_array_equal(got.labels, gt.labels)
            assert got.classes == gt.classes
            assert got.scene_kind == gt.scene_kind
        assert rec.scene_kinds == [gt.scene_kind for _, gt in items]
        assert rec.belt_indices() == [0, 3, 6]
        assert rec.info.scene_kind_counts == {"belt": 3, "simple": 2, "complex": 2}
        assert rec.info.ground_truth_frames == 7


def test_scene_kinds_without_the_metadata_record(tmp_path, rh):
    """A truncated file has no metadata record: scene kinds come from the meta messages."""
    items = [(rh.make_frame(i), rh.make_gt(i)) for i in range(5)]
    path = write_recording(tmp_path / "gt.mcap", items, color_format="png")
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    # keep every chunk and its message indexes, drop metadata, summary and footer
    end = max(
        ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        for ci in rh.chunk_indexes(path)
    )
    cut.write_bytes(data[:end])
    with pytest.warns(RecordingWarning, match="no footer"):
        rec = open_recording(cut)
    with rec:
        assert not rec.info.summary_complete
        assert rec.scene_kinds == [gt.scene_kind for _, gt in items]


def test_label_image_cut_from_its_metadata_is_not_ground_truth(tmp_path, rh):
    """A file cut between the last frame's label image and its metadata: that frame's scene
    kind is unknown, so it is not ground truth (it would be scored as a simple scene) and the
    reader says so in one line naming the frame; the other frames keep theirs."""
    items = [(rh.make_frame(i), rh.make_gt(i)) for i in range(6)]  # frame 5 is complex
    path = write_recording(tmp_path / "gt.mcap", items, color_format="rgb8", chunk_size=1)
    last = rh.chunk_indexes(path)[-1]  # one message a chunk: the last one is frame 5's meta
    assert last.message_start_time == items[5][0].timestamp_ns
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: last.chunk_start_offset])
    with pytest.warns(RecordingWarning) as caught:
        rec = open_recording(cut)
    with rec:
        assert len(rec) == 6
        assert rec.ground_truth(5) is None
        assert rec.scene_kinds == [gt.scene_kind for _, gt in items[:5]] + [None]
        assert rec.info.ground_truth_frames == 5
        np.testing.assert_array_equal(rec.ground_truth(4).labels, items[4][1].labels)
        line = next(str(w.message) for w in caught if "label image" in str(w.message))
        assert f"frame 5 (log time {items[5][0].timestamp_ns})" in line
        assert "not used as ground truth" in line and "\n" not in line
        assert line in rec.warnings


def test_labels_without_any_metadata_are_simple_scenes(tmp_path, rh):
    """A writer that gives label images only (no metadata topic at all): every labelled frame
    is ground truth of the default kind, with no warning."""
    top = Topics()
    labels = rh.make_gt(1).labels.astype("<u2").tobytes()
    msgs = []
    for i in range(3):
        t = rh.T0 + i * rh.DT
        msgs += [
            (top.calibration, rh.calibration(t, rh.K), t),
            (top.color, rh.raw_image(t, rh.W, rh.H, "rgb8", rh.rgb_bytes()), t),
            (top.depth, rh.raw_image(t, rh.W, rh.H, "16UC1", rh.depth_bytes()), t),
            (top.gt_labels, rh.raw_image(t, rh.W, rh.H, "16UC1", labels), t),
        ]
    path = rh.write_foxglove(tmp_path / "labels_only.mcap", msgs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)
        rec = open_recording(path)
    with rec:
        assert rec.scene_kinds == ["simple"] * 3
        assert all(rec.ground_truth(i) is not None for i in range(3))


def test_partial_ground_truth(tmp_path, rh):
    items = [(rh.make_frame(i), rh.make_gt(i) if i % 2 else None) for i in range(4)]
    path = write_recording(tmp_path / "gt.mcap", items, color_format="rgb8")
    with open_recording(path) as rec:
        assert rec.has_ground_truth
        assert [rec.ground_truth(i) is None for i in range(4)] == [True, False, True, False]
        assert rec.scene_kinds == [None, "simple", None, "belt"]


def test_calibration_written_on_change_and_read_per_frame(tmp_path, rh):
    k2 = Intrinsics(50.0, 50.0, 16.0, 12.0, rh.W, rh.H)
    fr = [rh.make_frame(i) for i in range(4)]
    fr[2] = Frame(fr[2].rgb, fr[2].depth, k2, fr[2].timestamp_ns)
    fr[3] = Frame(fr[3].rgb, fr[3].depth, k2, fr[3].timestamp_ns)
    path = write_recording(tmp_path / "k.mcap", fr, color_format="rgb8")
    assert _counts(path)[Topics().calibration] == 2
    with open_recording(path) as rec:
        assert rec.intrinsics == rh.K
        assert [rec[i].intrinsics for i in range(4)] == [rh.K, rh.K, k2, k2]
        assert [f.intrinsics for f in rec.frames()] == [rh.K, rh.K, k2, k2]


def test_missing_calibration_warns_and_uses_the_default(tmp_path, rh):
    msgs = []
    for i in range(3):
        t = rh.T0 + i * rh.DT
        msgs.append(("/cam/depth", rh.raw_image(t, rh.W, rh.H, "16UC1", rh.depth_bytes()), t))
        msgs.append(("/cam/rgb", rh.raw_image(t, rh.W, rh.H, "rgb8", rh.rgb_bytes()), t))
    path = rh.write_foxglove(tmp_path / "nocal.mcap", msgs)
    with pytest.warns(RecordingWarning, match="no calibration topic; using default intrinsics"):
        rec = open_recording(path)
    with rec:
        assert rec.intrinsics == Intrinsics.default_for(rh.W, rh.H)
        assert rec.info.intrinsics_source.startswith("default")
        assert rec[0].depth[0, 0] == pytest.approx(1.0)


def test_pairing_with_jitter(tmp_path, rh):
    """Colour jitters +-6 ms around depth; colour message 4 was lost, so depth 4 (33 +- 6 ms from
    the other colour messages) has no pair within the 20 ms tolerance."""
    rng = np.random.default_rng(1)
    msgs, depth_t = [], []
    for i in range(10):
        t = rh.T0 + i * rh.DT
        depth_t.append(t)
        jitter = int(rng.integers(-6_000_000, 6_000_000))
        rgb = np.full((rh.H, rh.W, 3), i, np.uint8).tobytes()
        msgs.append(("/d", rh.raw_image(t, rh.W, rh.H, "16UC1", rh.depth_bytes()), t))
        if i != 4:
            msgs.append(("/c", rh.raw_image(t + jitter, rh.W, rh.H, "rgb8", rgb), t + jitter))
    msgs.append(("/k", rh.calibration(rh.T0, rh.K), rh.T0))
    msgs.sort(key=lambda m: m[2])
    path = rh.write_foxglove(tmp_path / "jitter.mcap", msgs)
    with pytest.warns(
        RecordingWarning, match="1 of 10 /d messages have no /c message within 20 ms"
    ):
        rec = open_recording(path)
    with rec:
        assert len(rec) == 9
        expected = [t for i, t in enumerate(depth_t) if i != 4]
        np.testing.assert_array_equal(rec.timestamps_ns, expected)
        # each frame got the colour image of its own step (value i)
        assert [int(f.rgb[0, 0, 0]) for f in rec.frames()] == [0, 1, 2, 3, 5, 6, 7, 8, 9]
        assert rec.index_at(depth_t[5] + 1_000_000) == 4  # frame 4 is depth message 5
        assert rec.index_at(0) == 0
        assert rec.index_at(depth_t[-1] * 2) == 8
    with open_recording(path, pair_tolerance_ns=40_000_000) as rec:
        assert len(rec) == 10


def test_topic_overrides(tmp_path, rh, frames):
    path = write_recording(tmp_path / "a.mcap", frames, color_format="rgb8")
    t = Topics()
    with open_recording(
        path, color_topic=t.color, depth_topic=t.depth, calibration_topic=t.calibration
    ) as rec:
        assert len(rec) == len(frames)
    with pytest.raises(
        RecordingError,
        match=r"depth topic '/nope' not found \(found: .*"
        r"/camera/depth/image \[foxglove.RawImage, 16UC1\]",
    ):
        open_recording(path, depth_topic="/nope")
    with pytest.raises(
        RecordingError,
        match=r"/camera/color/image: foxglove.RawImage with "
        r"encoding 'rgb8' is not a depth image",
    ):
        open_recording(path, depth_topic=t.color)
    with pytest.raises(RecordingError, match="is not a camera calibration"):
        open_recording(path, calibration_topic=t.depth)


def test_custom_topics_are_found_by_schema_and_encoding(tmp_path, frames):
    topics = Topics(color="/a", depth="/b", calibration="/c", gt_labels="/d", gt_meta="/e")
    path = write_recording(tmp_path / "t.mcap", frames, topics=topics, color_format="rgb8")
    with open_recording(path) as rec:
        assert (rec.info.color_topic, rec.info.depth_topic) == ("/a", "/b")
        assert rec.info.calibration_topic == "/c"
        np.testing.assert_array_equal(rec[1].rgb, frames[1].rgb)


def test_frames_slice_and_bounds(tmp_path, frames):
    path = write_recording(tmp_path / "a.mcap", frames, color_format="rgb8")
    with open_recording(path, workers=1) as rec:
        assert [f.timestamp_ns for f in rec.frames(2, 4)] == [
            frames[2].timestamp_ns,
            frames[3].timestamp_ns,
        ]
        with pytest.raises(IndexError, match="out of range"):
            rec[len(frames)]
    with pytest.raises(RecordingError, match="closed"):
        rec[0]


def test_frames_stopped_early_leaves_no_worker_behind(tmp_path, frames):
    import threading

    path = write_recording(tmp_path / "a.mcap", frames * 5, color_format="png")
    before = threading.active_count()
    with open_recording(path, workers=2) as rec:
        it = rec.frames()
        next(it)
        it.close()
    assert threading.active_count() == before


def test_frames_are_read_only(tmp_path, frames):
    path = write_recording(tmp_path / "a.mcap", frames, color_format="rgb8")
    with open_recording(path) as rec:
        f = rec[0]
        with pytest.raises(ValueError, match="read-only"):
            f.depth[0, 0] = 1.0


def test_lazy_open_reads_no_chunk_payload(tmp_path, rh):
    """The compressed payload of every chunk after those holding frame 0 is damaged: opening
    still knows every frame and its time (summary and message indexes; frame 0's chunks give
    encodings, image size and calibration); only reading a damaged chunk's frame fails."""
    fr = [rh.make_frame(i) for i in range(8)]
    path = write_recording(tmp_path / "a.mcap", fr, color_format="rgb8", chunk_size=4000)
    later = [i for i, ci in enumerate(rh.chunk_indexes(path)) if ci.message_start_time > rh.T0]
    assert len(later) >= 4
    bad = tmp_path / "bad.mcap"
    offsets = rh.corrupt_chunk(path, bad, which=later)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)  # nothing damaged was even looked at
        rec = open_recording(bad)
    with rec:
        assert len(rec) == 8
        np.testing.assert_array_equal(rec.timestamps_ns, [f.timestamp_ns for f in fr])
        assert rec.intrinsics == rh.K
        np.testing.assert_array_equal(rec[0].depth, fr[0].depth)
        with pytest.raises(
            RecordingError,
            match=rf"chunk at offset ({'|'.join(map(str, offsets))}) "
            "is corrupt",
        ):
            rec[7]
        assert rec.info.summary_complete


def test_writer_is_atomic(tmp_path, frames):
    path = tmp_path / "a.mcap"
    with pytest.raises(RuntimeError, match="boom"), RecordingWriter(path) as w:
        w.write(frames[0])
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    w = RecordingWriter(path)
    w.write(frames[0])
    assert not path.exists()  # still a temporary file
    w.close()
    assert path.exists() and [p.name for p in tmp_path.iterdir()] == ["a.mcap"]
    with pytest.raises(ValueError, match="closed"):
        w.write(frames[0])


def test_writer_validates(tmp_path, frames):
    with pytest.raises(ValueError, match="color_format"):
        RecordingWriter(tmp_path / "a.mcap", color_format="webp")
    with pytest.raises(ValueError, match="distinct"):
        RecordingWriter(tmp_path / "a.mcap", topics=Topics(color="/x", depth="/x"))
    with RecordingWriter(tmp_path / "a.mcap") as w, pytest.raises(ValueError, match="same shape"):
        w.write(frames[0], GroundTruth(np.zeros((2, 2), np.uint16)))


def test_depth_encoding_on_the_wire(tmp_path, rh):
    """16UC1 is round(m * 1000) as uint16; 32FC1 is metres with NaN where invalid."""
    from mcap_protobuf.decoder import DecoderFactory

    f = rh.make_frame(0)
    for enc in ("16UC1", "32FC1"):
        path = write_recording(tmp_path / f"{enc}.mcap", [f], depth_encoding=enc)
        with open(path, "rb") as fh:
            msgs = [
                m
                for _, c, _, m in make_reader(
                    fh, decoder_factories=[DecoderFactory()]
                ).iter_decoded_messages(topics=[Topics().depth])
            ]
        (m,) = msgs
        assert (m.encoding, m.step) == (enc, rh.W * (2 if enc == "16UC1" else 4))
        if enc == "16UC1":
            mm = np.frombuffer(m.data, "<u2").reshape(rh.H, rh.W)
            np.testing.assert_array_equal(mm, np.rint(f.depth * 1000).astype(np.uint16))
        else:
            m32 = np.frombuffer(m.data, "<f4").reshape(rh.H, rh.W)
            assert np.isnan(m32[0, 0]) and np.isnan(m32).sum() == 1
            np.testing.assert_array_equal(m32[1:], f.depth[1:])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    h=st.integers(1, 9),
    w=st.integers(1, 9),
    n=st.integers(1, 4),
    seed=st.integers(0, 2**32 - 1),
    family=st.sampled_from(["foxglove", "ros2"]),
    color_format=st.sampled_from(LOSSLESS),
    depth_encoding=st.sampled_from(["16UC1", "32FC1"]),
    compression=st.sampled_from(["zstd", "lz4", "none"]),
)
def test_round_trip_property(
    tmp_path_factory, h, w, n, seed, family, color_format, depth_encoding, compression
):
    rng = np.random.default_rng(seed)
    k = Intrinsics.default_for(w, h)
    frames = []
    for i in range(n):
        mm = rng.integers(0, 65536, (h, w)).astype(np.uint16)
        depth = mm.astype(np.float32) / np.float32(1000)
        if depth_encoding == "32FC1":  # any positive float32 survives 32FC1
            depth = np.where(mm > 0, rng.uniform(0.01, 100, (h, w)), 0).astype(np.float32)
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        frames.append(Frame(rgb, depth, k, 10**9 + i * 10**8))
    path = tmp_path_factory.mktemp("prop") / "p.mcap"
    write_recording(
        path,
        frames,
        family=family,
        color_format=color_format,
        depth_encoding=depth_encoding,
        compression=compression,
    )
    with open_recording(path) as rec:
        got = list(rec.frames())
    assert len(got) == n
    for a, b in zip(got, frames, strict=True):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        assert a.timestamp_ns == b.timestamp_ns


def test_unchunked_file_is_read_without_complaint(tmp_path, rh):
    """MCAP allows messages outside chunks (use_chunking=False): scanned, no damage warning."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap.writer import Writer
    from mcap_protobuf.schema import register_schema

    p = tmp_path / "flat.mcap"
    with open(p, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        sid = register_schema(w, RawImage)
        d = w.register_channel("/d", "protobuf", sid)
        c = w.register_channel("/c", "protobuf", sid)
        for i in range(3):
            t = rh.T0 + i * rh.DT
            depth = rh.raw_image(t, rh.W, rh.H, "16UC1", rh.depth_bytes(value_mm=1000 + i))
            w.add_message(d, log_time=t, publish_time=t, data=depth.SerializeToString())
            rgb = rh.raw_image(t, rh.W, rh.H, "rgb8", rh.rgb_bytes())
            w.add_message(c, log_time=t, publish_time=t, data=rgb.SerializeToString())
        w.finish()
    with pytest.warns(RecordingWarning) as caught:
        rec = open_recording(p)
    assert [str(x.message) for x in caught if "calibration" not in str(x.message)] == []
    with rec:
        assert len(rec) == 3 and rec.info.summary_complete
        assert rec[2].depth[5, 5] == pytest.approx(1.002)
