"""Foxglove image payloads read in place (wastseg.io._codec.raw_image_view and
compressed_image_view): the same fields as the protobuf runtime, or None so that the runtime
decides; frames read that way own their pixels."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError
from google.protobuf.timestamp_pb2 import Timestamp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wastseg.io import open_recording, write_recording
from wastseg.io._codec import compressed_image_view, raw_image_view

TEXT = st.text(max_size=12)


def stamp(t: int) -> Timestamp:
    return Timestamp(seconds=t // 10**9, nanos=t % 10**9)


U32 = st.integers(0, 2**32 - 1)


def _runtime_raw(payload: bytes):  # noqa: ANN202
    try:
        m = RawImage.FromString(payload)
    except DecodeError:
        return None
    return (m.width, m.height, m.encoding, m.step, bytes(m.data))


def _runtime_compressed(payload: bytes):  # noqa: ANN202
    try:
        m = CompressedImage.FromString(payload)
    except DecodeError:
        return None
    return (m.format, bytes(m.data))


def _as_tuple(v):  # noqa: ANN001, ANN202
    return None if v is None else (*v[:-1], bytes(v[-1]))


@settings(max_examples=200, deadline=None)
@given(
    w=U32, h=U32, step=U32, enc=TEXT, frame_id=TEXT, data=st.binary(max_size=64),
    t=st.integers(0, 2**62), extra=st.binary(max_size=8),
)  # fmt: skip
def test_raw_image_fields_match_the_protobuf_runtime(w, h, step, enc, frame_id, data, t, extra):
    m = RawImage(width=w, height=h, step=step, encoding=enc, frame_id=frame_id, data=data)
    m.timestamp.CopyFrom(stamp(t))
    payload = m.SerializeToString()
    got = raw_image_view(memoryview(payload))
    assert got is not None
    assert isinstance(got[-1], memoryview)
    assert _as_tuple(got) == _runtime_raw(payload)
    # an unknown field (number 15, bytes) is skipped by both
    tail = payload + b"\x7a" + bytes([len(extra)]) + extra
    assert _as_tuple(raw_image_view(memoryview(tail))) == _runtime_raw(tail)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=st.binary(max_size=40),
    fmt=TEXT,
    cut=st.integers(0, 200),
    flips=st.lists(st.tuples(st.integers(0, 200), st.integers(0, 255)), max_size=3),
)
def test_damaged_payloads_give_the_runtimes_answer_or_none(data, fmt, cut, flips):
    """Whatever the bytes, the in-place reader either agrees with the runtime or declines."""
    for cls, view, runtime in (
        (RawImage, raw_image_view, _runtime_raw),
        (CompressedImage, compressed_image_view, _runtime_compressed),
    ):
        m = cls(data=data, frame_id=fmt)
        m.timestamp.CopyFrom(stamp(123456789))
        raw = bytearray(m.SerializeToString())
        for pos, byte in flips:
            if raw:
                raw[pos % len(raw)] = byte
        payload = bytes(raw[: cut % (len(raw) + 1)])
        got = view(memoryview(payload))
        if got is not None:
            assert _as_tuple(got) == runtime(payload)


def test_what_the_reader_declines():
    ok = RawImage(width=2, height=1, encoding="mono16", step=4, data=b"abcd").SerializeToString()
    assert raw_image_view(memoryview(ok)) is not None
    # width (field 2) last sent as a varint instead of fixed32: left to the runtime
    assert raw_image_view(memoryview(ok + b"\x10\x05")) is None
    assert _as_tuple(raw_image_view(memoryview(b"\x10\x05" + ok))) == _runtime_raw(b"\x10\x05" + ok)
    # encoding (field 4) not UTF-8
    assert raw_image_view(memoryview(ok + b"\x22\x02\xff\xfe")) is None
    # a group (wire type 3) and a field number 0
    assert raw_image_view(memoryview(ok + b"\x7b\x7c")) is None
    assert raw_image_view(memoryview(ok + b"\x00\x00")) is None
    # truncated inside data, and a varint of 11 bytes
    assert raw_image_view(memoryview(ok[:-1])) is None
    assert raw_image_view(memoryview(ok + b"\x08" + b"\xff" * 10 + b"\x01")) is None
    # the timestamp submessage is checked as the runtime checks it
    assert raw_image_view(memoryview(b"\x0a\x02\x08\xff" + ok)) is None
    assert raw_image_view(memoryview(b"\x0a\x00" + ok)) is not None
    # fields absent: the proto3 defaults
    assert _as_tuple(raw_image_view(memoryview(b""))) == (0, 0, "", 0, b"")
    assert _as_tuple(compressed_image_view(memoryview(b""))) == ("", b"")


@pytest.mark.parametrize("color_format", ["rgb8", "bgr8", "jpeg", "png"])
@pytest.mark.parametrize("depth_encoding", ["16UC1", "32FC1"])
def test_frames_read_in_place_own_their_pixels(tmp_path, frames, color_format, depth_encoding):
    path = write_recording(
        tmp_path / "a.mcap", frames, color_format=color_format, depth_encoding=depth_encoding
    )
    with open_recording(path) as rec:
        got = list(rec.frames()) + [rec[0]]
    for f in got:
        for a in (f.rgb, f.depth):
            assert not a.flags.writeable
            # the read-only array is a view of an array owning its memory, not of a chunk
            assert isinstance(a.base, np.ndarray) and a.base.flags.owndata
    if color_format != "jpeg":
        np.testing.assert_array_equal(got[0].rgb, frames[0].rgb)
    np.testing.assert_array_equal(got[-1].depth, frames[0].depth)


def test_ros2_frames_are_unchanged(tmp_path, frames):
    path = write_recording(tmp_path / "r.mcap", frames, family="ros2", color_format="rgb8")
    with open_recording(path) as rec:
        for a, b in zip(rec.frames(), frames, strict=True):
            np.testing.assert_array_equal(a.rgb, b.rgb)
            np.testing.assert_array_equal(a.depth, b.depth)
