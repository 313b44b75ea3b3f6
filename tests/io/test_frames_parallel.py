"""frames() with worker threads (one task per chunk's frames): same frames, same order, as
reading them one by one, whatever the chunking."""

from __future__ import annotations

import numpy as np
import pytest

from wastseg.errors import RecordingWarning
from wastseg.io import open_recording, write_recording


def _same(a, b) -> None:  # noqa: ANN001
    assert a.timestamp_ns == b.timestamp_ns and a.key == b.key
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)


@pytest.mark.parametrize("workers", [2, 3])
@pytest.mark.parametrize(
    ("chunk_size", "compression"),
    [(5000, "zstd"), (2600, "lz4"), (7000, "none"), (10_000_000, "zstd")],
    ids=["split-frames", "lz4", "none", "one-chunk"],
)
def test_parallel_frames_equal_random_access(tmp_path, rh, workers, chunk_size, compression):
    frames = [rh.make_frame(i) for i in range(23)]
    path = write_recording(
        tmp_path / "a.mcap",
        frames,
        color_format="rgb8",
        chunk_size=chunk_size,
        compression=compression,
    )
    with open_recording(path, workers=workers) as rec:
        if chunk_size == 5000:  # colour and depth of some frames in different chunks
            _pos, split = rec._chunk_schedule(range(len(rec)))  # noqa: SLF001
            assert split.any() and not split.all()
        got = list(rec.frames())
        assert len(got) == len(frames)
        for i, f in enumerate(got):
            _same(f, rec[i])
            np.testing.assert_array_equal(f.rgb, frames[i].rgb)
        sub = list(rec.frames(5, 17))
        assert [f.timestamp_ns for f in sub] == [f.timestamp_ns for f in frames[5:17]]
        for f, g in zip(sub, got[5:17], strict=True):
            _same(f, g)


def test_unchunked_recording_in_parallel(tmp_path, rh):
    """Messages outside chunks (one task group of at most _TASK_FRAMES frames each)."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap.writer import Writer
    from mcap_protobuf.schema import register_schema

    p = tmp_path / "flat.mcap"
    n = 20
    with open(p, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        sid = register_schema(w, RawImage)
        d = w.register_channel("/d", "protobuf", sid)
        c = w.register_channel("/c", "protobuf", sid)
        for i in range(n):
            t = rh.T0 + i * rh.DT
            depth = rh.raw_image(t, rh.W, rh.H, "16UC1", rh.depth_bytes(value_mm=1000 + i))
            w.add_message(d, log_time=t, publish_time=t, data=depth.SerializeToString())
            rgb = rh.raw_image(t, rh.W, rh.H, "rgb8", rh.rgb_bytes())
            w.add_message(c, log_time=t, publish_time=t, data=rgb.SerializeToString())
        w.finish()
    with pytest.warns(RecordingWarning):  # no calibration
        rec = open_recording(p, workers=2)
    with rec:
        got = list(rec.frames())
    assert [f.timestamp_ns for f in got] == [rh.T0 + i * rh.DT for i in range(n)]
    assert [float(f.depth[5, 5]) for f in got] == pytest.approx([1.0 + i / 1000 for i in range(n)])
