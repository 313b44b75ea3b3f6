"""Pixel encodings at the I/O edge: wastseg arrays <-> image message payloads.

Private helpers; they trust their inputs (the public writer and reader validate).
Colour is RGB uint8 inside wastseg; depth is float32 metres with 0 = invalid.
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np
import simplejpeg
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.descriptor import FieldDescriptor

from wastseg.types import MM_PER_M

#: Raw colour encodings -> (channels, channel order as read from the wire).
COLOR_RAW: Final = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "8UC3": 3}
#: Compressed colour formats written by wastseg.
COLOR_COMPRESSED: Final = ("jpeg", "png")
#: Depth encodings -> bytes per pixel.
DEPTH_RAW: Final = {"16UC1": 2, "mono16": 2, "32FC1": 4}
#: Label images are written with this encoding.
LABEL_ENCODING: Final = "16UC1"
_UINT16_MAX: Final = np.iinfo(np.uint16).max
_MM_PER_M_F32: Final = np.float32(MM_PER_M)
_JPEG_SOI: Final = b"\xff\xd8\xff"


def encode_color_raw(rgb: np.ndarray, encoding: str) -> bytes:
    """(H, W, 3) uint8 RGB -> row-major bytes in ``encoding`` (step = width * channels)."""
    if encoding == "rgb8":
        out = rgb
    elif encoding in ("bgr8", "8UC3"):
        out = rgb[:, :, ::-1]
    elif encoding == "rgba8":
        out = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2RGBA)
    elif encoding == "bgra8":
        out = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGRA)
    else:  # pragma: no cover - validated by the caller
        raise ValueError(encoding)
    return np.ascontiguousarray(out).tobytes()


def encode_color_compressed(rgb: np.ndarray, fmt: str, jpeg_quality: int = 90) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG or PNG bytes."""
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover - OpenCV fails only on an empty image
        raise ValueError(f"OpenCV could not encode a {rgb.shape} image as {fmt}")
    return buf.tobytes()


def encode_depth(depth_m: np.ndarray, encoding: str) -> bytes:
    """(H, W) float32 metres -> bytes: 16UC1/mono16 = round(mm) as uint16 (0 stays 0, clipped
    at 65535 mm); 32FC1 = metres as little-endian float32 with NaN for invalid."""
    if encoding == "32FC1":
        d = np.where(depth_m > 0, depth_m, np.float32(np.nan)).astype("<f4", copy=False)
        return d.tobytes()
    mm = np.rint(np.clip(depth_m, 0.0, _UINT16_MAX / MM_PER_M) * MM_PER_M)
    return mm.astype("<u2").tobytes()


def encode_labels(labels: np.ndarray) -> bytes:
    """(H, W) uint16 instance ids -> little-endian bytes."""
    return np.ascontiguousarray(labels, dtype="<u2").tobytes()


# ---------------------------------------------------------------------------------------------
# Decoding (the reader). Each raises ValueError with a short problem text; the caller adds the
# file, topic and log time.
# ---------------------------------------------------------------------------------------------
def _rows(data, width: int, height: int, step: int, bpp: int, dtype: str) -> np.ndarray:  # noqa: ANN001
    row = width * bpp
    if width <= 0 or height <= 0:
        raise ValueError(f"image size {width}x{height} is empty")
    if step < row:
        raise ValueError(f"step {step} is less than width {width} x {bpp} bytes")
    if len(data) != step * height:
        raise ValueError(
            f"data is {len(data)} bytes, expected {step * height} "
            f"({height} rows x step {step}; {width}x{height} at {bpp} bytes a pixel)"
        )
    buf = np.frombuffer(data, dtype=np.uint8).reshape(height, step)[:, :row]
    return buf if dtype == "u1" else buf.view(dtype)


def decode_depth(
    data,
    width: int,
    height: int,
    step: int,
    encoding: str,
    bigendian: bool = False,  # noqa: ANN001
) -> np.ndarray:
    """Raw depth payload -> (H, W) float32 metres, 0 = invalid (NaN, inf, <= 0 too)."""
    if encoding in ("16UC1", "mono16"):
        raw = _rows(data, width, height, step, 2, ">u2" if bigendian else "<u2")
        # One pass, no float32 temporary: the ufunc casts each block of uint16 to float32 and
        # divides it, bit for bit what ``raw.astype(np.float32) / 1000`` gives.
        return np.divide(raw, _MM_PER_M_F32, dtype=np.float32)
    if encoding == "32FC1":
        raw = _rows(data, width, height, step, 4, ">f4" if bigendian else "<f4")
        d = raw.astype(np.float32)
        d[~(np.isfinite(d) & (d > 0))] = 0.0
        return d
    raise ValueError(f"unsupported depth encoding {encoding!r} (supported: {sorted(DEPTH_RAW)})")


_TO_RGB: Final = {
    "bgr8": cv2.COLOR_BGR2RGB,
    "8UC3": cv2.COLOR_BGR2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
}


def decode_color_raw(  # noqa: ANN001
    data, width: int, height: int, step: int, encoding: str, *, copy: bool = False
) -> np.ndarray:
    """Raw colour payload -> (H, W, 3) uint8 RGB (``copy``: never a view of ``data``, for a
    ``data`` that is a view of a larger buffer)."""
    ch = COLOR_RAW.get(encoding)
    if ch is None:
        raise ValueError(
            f"unsupported colour encoding {encoding!r} (supported: {sorted(COLOR_RAW)})"
        )
    px = _rows(data, width, height, step, ch, "u1").reshape(height, width, ch)
    if encoding == "rgb8":
        return px.copy() if copy else px
    return cv2.cvtColor(px, _TO_RGB[encoding])


def decode_color_compressed(data, fmt: str) -> np.ndarray:  # noqa: ANN001
    """JPEG/PNG bytes -> (H, W, 3) uint8 RGB.

    A JPEG without EXIF goes to libjpeg-turbo through simplejpeg (accurate integer IDCT and
    fancy upsampling, the same settings as OpenCV's: identical pixels, ~25% less CPU than
    ``cv2.imdecode``). Anything else, and any JPEG simplejpeg refuses (CMYK, 12-bit, damaged:
    it is strict where OpenCV decodes what it can), goes to ``cv2.imdecode``, which also applies
    an EXIF orientation.
    """
    if _plain_jpeg(data):
        try:
            return simplejpeg.decode_jpeg(data, colorspace="RGB", fastdct=False, fastupsample=False)
        except ValueError:
            pass  # OpenCV below decides: it decodes what it can, or the caller gets the error
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB) if len(buf) else None
    if img is None:
        raise ValueError(f"cannot decode the {fmt or 'compressed'} image ({len(buf)} bytes)")
    return img


def _plain_jpeg(data) -> bool:  # noqa: ANN001
    """Whether ``data`` starts like a JPEG and has no EXIF segment before its first scan."""
    view = memoryview(data)
    if bytes(view[:3]) != _JPEG_SOI:
        return False
    pos, n = 2, len(view)
    while pos + 4 <= n:
        if view[pos] != 0xFF:
            return False  # not a marker where one must be: let OpenCV judge the file
        marker = view[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0xDA:  # start of scan: no EXIF before the image data
            return True
        length = (view[pos + 2] << 8) | view[pos + 3]
        if marker == 0xE1 and bytes(view[pos + 4 : pos + 10]) == b"Exif\x00\x00":
            return False
        pos += 2 + length
    return False


def decode_labels(data, width: int, height: int, step: int, encoding: str) -> np.ndarray:  # noqa: ANN001
    """Raw 16UC1/mono16 label payload -> (H, W) uint16 instance ids."""
    if encoding not in ("16UC1", "mono16"):
        raise ValueError(f"label image encoding {encoding!r} is not 16UC1")
    return _rows(data, width, height, step, 2, "<u2").astype(np.uint16)


# ---------------------------------------------------------------------------------------------
# Foxglove image messages read in place. The protobuf runtime copies a message's ``data`` twice
# (payload -> message -> bytes; ~0.1 ms a 640x480 depth image, with the GIL held); these read
# the wire format and return a view of the payload instead. Anything they do not handle
# exactly as the runtime would (groups, a field with an unexpected wire type, bad UTF-8,
# truncation) returns None: the caller then uses the protobuf runtime, errors and all.
# ---------------------------------------------------------------------------------------------
_WIRE: Final = {
    FieldDescriptor.TYPE_FIXED32: 5,
    FieldDescriptor.TYPE_UINT32: 0,
    FieldDescriptor.TYPE_STRING: 2,
    FieldDescriptor.TYPE_BYTES: 2,
    FieldDescriptor.TYPE_MESSAGE: 2,
}


def _layout(cls: type) -> dict[str, tuple[int, int]]:
    """Field name -> (number, wire type) from the generated class's descriptor."""
    return {f.name: (f.number, _WIRE[f.type]) for f in cls.DESCRIPTOR.fields}


_RAW_FIELDS: Final = _layout(RawImage)
_COMPRESSED_FIELDS: Final = _layout(CompressedImage)


def _varint(buf: memoryview, pos: int) -> tuple[int, int]:
    """(value, next position); IndexError or ValueError when malformed."""
    b = buf[pos]
    if b < 0x80:
        return b, pos + 1
    value, shift = b & 0x7F, 7
    while True:
        pos += 1
        b = buf[pos]
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos + 1
        shift += 7
        if shift >= 70:
            raise ValueError("varint longer than 10 bytes")


def _wire_fields(buf: memoryview) -> dict[int, tuple[int, int | memoryview]]:
    """Field number -> (wire type, value) of one message, the last occurrence winning (as
    protobuf does for singular fields); LEN values are views. IndexError or ValueError when the
    message is malformed or uses groups."""
    out: dict[int, tuple[int, int | memoryview]] = {}
    pos, n = 0, len(buf)
    while pos < n:
        tag, pos = _varint(buf, pos)
        number, wire = tag >> 3, tag & 7
        if number == 0:
            raise ValueError("field number 0")
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 5:
            if pos + 4 > n:
                raise ValueError("truncated fixed32")
            value = int.from_bytes(buf[pos : pos + 4], "little")
            pos += 4
        elif wire == 1:
            if pos + 8 > n:
                raise ValueError("truncated fixed64")
            value = 0
            pos += 8
        elif wire == 2:
            length, pos = _varint(buf, pos)
            if pos + length > n:
                raise ValueError("truncated length-delimited field")
            value = buf[pos : pos + length]
            pos += length
        else:
            raise ValueError(f"wire type {wire}")
        out[number] = (wire, value)
    return out


def _pick(fields: dict, layout: dict[str, tuple[int, int]], name: str, default):  # noqa: ANN001, ANN202
    number, wire = layout[name]
    got_wire, value = fields.get(number, (wire, default))
    if got_wire != wire:
        raise ValueError(f"{name} has wire type {got_wire}")
    return value


def _text(view) -> str:  # noqa: ANN001
    return bytes(view).decode("utf-8")  # strict, as protobuf is for proto3 strings


def _common(fields: dict, layout: dict[str, tuple[int, int]]) -> None:
    """Check the fields wastseg does not use as the protobuf runtime would."""
    _text(_pick(fields, layout, "frame_id", b""))
    stamp = _pick(fields, layout, "timestamp", None)
    if stamp is not None:
        _wire_fields(stamp)


def raw_image_view(payload: memoryview) -> tuple[int, int, str, int, memoryview] | None:
    """(width, height, encoding, step, data view) of a foxglove.RawImage payload, or None (see
    above)."""
    try:
        f = _wire_fields(payload)
        _common(f, _RAW_FIELDS)
        data = _pick(f, _RAW_FIELDS, "data", payload[:0])
        return (
            _pick(f, _RAW_FIELDS, "width", 0) & 0xFFFFFFFF,
            _pick(f, _RAW_FIELDS, "height", 0) & 0xFFFFFFFF,
            _text(_pick(f, _RAW_FIELDS, "encoding", b"")),
            _pick(f, _RAW_FIELDS, "step", 0) & 0xFFFFFFFF,
            data,
        )
    except (IndexError, ValueError):
        return None


def compressed_image_view(payload: memoryview) -> tuple[str, memoryview] | None:
    """(format, data view) of a foxglove.CompressedImage payload, or None (see above)."""
    try:
        f = _wire_fields(payload)
        _common(f, _COMPRESSED_FIELDS)
        data = _pick(f, _COMPRESSED_FIELDS, "data", payload[:0])
        return _text(_pick(f, _COMPRESSED_FIELDS, "format", b"")), data
    except (IndexError, ValueError):
        return None
