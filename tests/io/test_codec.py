"""Pixel decoding at the I/O edge: the libjpeg-turbo (simplejpeg) JPEG path gives OpenCV's
pixels exactly, OpenCV still handles what that path does not, and depth conversion is exact."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
import simplejpeg

from wastseg.io._codec import _plain_jpeg, decode_color_compressed, decode_depth


def _image(h: int = 96, w: int = 128, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = (rng.random((h, w, 3)) * 255).astype(np.uint8)
    return cv2.GaussianBlur(noise, (7, 7), 0)  # smooth enough for JPEG, still detailed


def _jpeg(img: np.ndarray, *params: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, list(params))
    assert ok
    return buf.tobytes()


def _opencv(data: bytes) -> np.ndarray | None:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR_RGB)


def _with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """``jpeg`` with an APP1 EXIF segment (one IFD entry: Orientation) after its SOI."""
    tiff = b"MM\x00\x2a" + struct.pack(">I", 8) + struct.pack(">H", 1)
    tiff += struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    body = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(body) + 2) + body + jpeg[2:]


SAMPLINGS = {
    "420": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420,
    "422": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422,
    "444": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
}


@pytest.mark.parametrize("sampling", sorted(SAMPLINGS))
@pytest.mark.parametrize("quality", [50, 90, 100])
@pytest.mark.parametrize("progressive", [False, True])
def test_jpeg_fast_path_gives_opencvs_pixels(sampling, quality, progressive):
    img = _image(37, 53)  # odd sizes: partial MCUs at the right and bottom edges
    data = _jpeg(
        img,
        cv2.IMWRITE_JPEG_QUALITY,
        quality,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
        SAMPLINGS[sampling],
        cv2.IMWRITE_JPEG_PROGRESSIVE,
        int(progressive),
    )
    assert _plain_jpeg(data)
    # the path taken really is simplejpeg, and it agrees with OpenCV to the last bit
    fast = simplejpeg.decode_jpeg(data, colorspace="RGB")
    np.testing.assert_array_equal(fast, _opencv(data))
    got = decode_color_compressed(data, "jpeg")
    assert got.dtype == np.uint8 and got.shape == (37, 53, 3)
    np.testing.assert_array_equal(got, _opencv(data))


def test_grayscale_jpeg_becomes_three_equal_channels():
    gray = _image()[:, :, 1]
    data = _jpeg(gray, cv2.IMWRITE_JPEG_QUALITY, 90)
    assert _plain_jpeg(data)
    got = decode_color_compressed(data, "jpeg")
    assert got.shape == (96, 128, 3)
    np.testing.assert_array_equal(got, _opencv(data))
    np.testing.assert_array_equal(got[:, :, 0], got[:, :, 2])


def test_exif_jpeg_goes_to_opencv_which_applies_the_orientation():
    data = _with_exif_orientation(_jpeg(_image(), cv2.IMWRITE_JPEG_QUALITY, 90), 6)
    assert not _plain_jpeg(data)
    got = decode_color_compressed(data, "jpeg")
    assert got.shape == (128, 96, 3)  # orientation 6: rotated a quarter turn
    np.testing.assert_array_equal(got, _opencv(data))


def test_damaged_jpeg_that_opencv_still_decodes_is_decoded_as_before():
    data = bytearray(_jpeg(_image(), cv2.IMWRITE_JPEG_QUALITY, 90))
    data[-10:-8] = b"\xff\xd9"  # an early end-of-image marker: a libjpeg warning, not an error
    data = bytes(data)
    with pytest.raises(ValueError, match="Corrupt JPEG"):
        simplejpeg.decode_jpeg(data, colorspace="RGB")  # strict
    expected = _opencv(data)
    assert expected is not None
    np.testing.assert_array_equal(decode_color_compressed(data, "jpeg"), expected)


@pytest.mark.parametrize(
    "data",
    [b"", b"\xff\xd8\xff", b"\xff\xd8\xff\xe0\x00\x10garbage", b"not an image at all"],
    ids=["empty", "soi-only", "garbage-after-app0", "text"],
)
def test_undecodable_colour_raises_one_line(data):
    with pytest.raises(ValueError, match=rf"cannot decode the jpeg image \({len(data)} bytes\)"):
        decode_color_compressed(data, "jpeg")


def test_truncated_jpeg_raises():
    data = _jpeg(_image(), cv2.IMWRITE_JPEG_QUALITY, 90)
    with pytest.raises(ValueError, match="cannot decode the jpeg image"):
        decode_color_compressed(data[: len(data) // 2], "jpeg")


def test_png_is_not_taken_for_jpeg():
    img = _image(20, 30)
    ok, buf = cv2.imencode(".png", img[:, :, ::-1])
    assert ok and not _plain_jpeg(buf.tobytes())
    np.testing.assert_array_equal(decode_color_compressed(buf.tobytes(), "png"), img)


def test_plain_jpeg_marker_walk():
    base = _jpeg(_image(16, 16), cv2.IMWRITE_JPEG_QUALITY, 90)
    assert _plain_jpeg(base)
    assert not _plain_jpeg(b"\xff\xd8\xff")  # no scan before the end of the data
    assert not _plain_jpeg(b"\xff\xd8\xff\xe0\x00\x04\x00\x00junk")  # no marker where one must be
    # an APP1 segment that is not EXIF (e.g. XMP) keeps the fast path
    xmp = b"http://ns.adobe.com/xap/1.0/\x00<x/>"
    seg = b"\xff\xe1" + struct.pack(">H", len(xmp) + 2) + xmp
    assert _plain_jpeg(base[:2] + seg + base[2:])


@pytest.mark.parametrize("dtype", ["<u2", ">u2"])
def test_depth_16uc1_is_exactly_mm_over_1000_for_every_value(dtype):
    mm = np.arange(65536, dtype=np.uint16).reshape(256, 256)
    raw = mm.astype(dtype).tobytes()
    got = decode_depth(raw, 256, 256, 512, "16UC1", bigendian=dtype == ">u2")
    expected = mm.astype(np.float32) / np.float32(1000.0)
    assert got.dtype == np.float32 and got.shape == (256, 256)
    np.testing.assert_array_equal(got.view(np.uint32), expected.view(np.uint32))  # bit for bit


def test_depth_with_row_padding():
    mm = np.array([[0, 1, 999], [1000, 1234, 65535]], dtype="<u2")
    padded = np.zeros((2, 5), "<u2")
    padded[:, :3] = mm
    got = decode_depth(padded.tobytes(), 3, 2, 10, "mono16")
    np.testing.assert_array_equal(got, mm.astype(np.float32) / np.float32(1000.0))
    assert got.flags.c_contiguous
    assert got[1, 2] == np.float32(65.535)
