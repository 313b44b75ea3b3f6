"""Read RGB-D frames from an MCAP recording, lazily.

>>> with open_recording("recordings/demo.mcap") as rec:  # doctest: +SKIP
...     print(len(rec), rec.info.resolution)
...     for frame in rec.frames():
...         ...

Topics are found by schema and image encoding (override with ``color_topic=`` etc.); colour and
depth are paired by nearest log time. Opening reads only the footer, the summary and the
message indexes, plus the one chunk that holds the first messages (to learn image encodings and
the calibration); ``rec[i]`` decompresses only the chunk(s) holding frame ``i``. See
``docs/formats.md`` for everything that is assumed.
"""

from __future__ import annotations

import json
import os
import stat
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from functools import cached_property
from pathlib import Path
from typing import Any, Final, Literal

import cv2
import numpy as np

from wastseg.errors import RecordingError, RecordingWarning
from wastseg.io import _messages as M
from wastseg.io._codec import (
    compressed_image_view,
    decode_color_compressed,
    decode_color_raw,
    decode_depth,
    decode_labels,
    raw_image_view,
)
from wastseg.io._info import RecordingInfo, TopicInfo
from wastseg.io._mcap_index import ChannelMessages, ChunkCache, ChunkError, McapIndex, build_index
from wastseg.io._topics import (
    ACCEPT,
    ACCEPTS,
    ImageTopic,
    calibration_rank,
    compressed_format,
    image_rank,
    nearest,
)
from wastseg.io.writer import GT_METADATA_NAME, Topics
from wastseg.types import NS_PER_S, SCENE_KINDS, Frame, GroundTruth, Intrinsics

_DEFAULT_TOPICS: Final = Topics()
_NS_PER_MS: Final = 1_000_000
#: At most this many frames per frames() worker task (a task is one chunk's frames).
_TASK_FRAMES: Final = 8


class Recording:
    """An open MCAP recording; see :func:`open_recording`.

    Attributes
    ----------
    path : Path
        As given.
    info : RecordingInfo
        Summary of the file (computed on first use).
    warnings : list of str
        One line per thing skipped or assumed while opening (also issued as
        :class:`~wastseg.errors.RecordingWarning`).
    intrinsics : Intrinsics
        From the first calibration message, or :meth:`Intrinsics.default_for` the frame size.
    timestamps_ns : (N,) int64 ndarray
        Log time of each frame's depth message.
    has_ground_truth : bool
        Whether the recording has a ground-truth label topic with messages paired to frames.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        color_topic: str | None = None,
        depth_topic: str | None = None,
        calibration_topic: str | None = None,
        pair_tolerance_ns: int = 20_000_000,
        gt_labels_topic: str = _DEFAULT_TOPICS.gt_labels,
        gt_meta_topic: str = _DEFAULT_TOPICS.gt_meta,
        workers: int | None = None,
    ) -> None:
        self.path = Path(path)
        if pair_tolerance_ns < 0:
            raise ValueError(f"`pair_tolerance_ns` {pair_tolerance_ns} must be non-negative")
        self.pair_tolerance_ns = int(pair_tolerance_ns)
        self._workers = max(1, workers if workers is not None else min(4, os.cpu_count() or 1))
        self._fd: int | None = None
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror})") from None
        self._fd = fd
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise RecordingError(f"{self.path}: not a regular file")
            self._key_prefix = str(self.path.resolve())
            self.warnings: list[str] = []
            self._index: McapIndex = build_index(self.path, fd)
            self._cache = ChunkCache(self._index, fd)
            self._warn(*self._index.warnings)
            self._decoders: dict[int, M.Decoder] = {}
            self._viewers: dict[int, Any] = {}
            self._open(color_topic, depth_topic, calibration_topic, gt_labels_topic, gt_meta_topic)
        except BaseException:
            self.close()
            raise

    # -- opening -------------------------------------------------------------------------------
    def _warn(self, *lines: str) -> None:
        for line in lines:
            self.warnings.append(line)
            warnings.warn(line, RecordingWarning, stacklevel=4)

    def _open(self, color, depth, calibration, gt_labels, gt_meta) -> None:  # noqa: ANN001
        idx = self._index
        self._topics: dict[str, int] = {}
        for cid, ch in sorted(idx.channels.items()):
            prev = self._topics.get(ch.topic)
            if prev is None or len(self._msgs(cid)) > len(self._msgs(prev)):
                self._topics[ch.topic] = cid
        self._kinds = {
            cid: M.channel_kind(ch, idx.schemas.get(ch.schema_id))
            for cid, ch in idx.channels.items()
        }
        self._images = {
            cid: self._sniff(cid)
            for cid in self._topics.values()
            if self._kinds[cid] in (M.RAW, M.COMPRESSED)
        }
        gt_topics = {gt_labels, gt_meta}
        self._depth = self._choose("depth", depth, gt_topics)
        self._color = self._choose("colour", color, gt_topics)
        d_img, c_img = self._images[self._depth], self._images[self._color]
        if (
            d_img.width
            and c_img.width
            and (d_img.width, d_img.height) != (c_img.width, c_img.height)
        ):
            raise RecordingError(
                f"{self.path}: colour {c_img.topic} is {c_img.width}x{c_img.height} but depth "
                f"{d_img.topic} is {d_img.width}x{d_img.height}; depth registered to the colour "
                "image (same size) is required"
            )
        self._pair()
        self._calib = self._choose_calibration(calibration)
        self._init_intrinsics(d_img)
        self._init_ground_truth(gt_labels, gt_meta)

    def _msgs(self, cid: int) -> ChannelMessages:
        m = self._index.messages.get(cid)
        if m is None:
            empty = np.zeros(0, np.int64)
            m = ChannelMessages(empty, empty.astype(np.int32), empty)
        return m

    def _decoder(self, cid: int) -> M.Decoder:
        dec = self._decoders.get(cid)
        if dec is None:
            ch = self._index.channels[cid]
            dec = self._decoders[cid] = M.make_decoder(ch, self._index.schemas.get(ch.schema_id))
        return dec

    def _in_place(self, cid: int) -> Any:
        """For a Foxglove image channel, the function turning a payload into its ``*Msg`` with
        ``data`` a view of the payload (None when it cannot); else None."""
        if cid not in self._viewers:
            ch = self._index.channels[cid]
            name = self._schema_name(cid) if ch.message_encoding == "protobuf" else ""
            self._viewers[cid] = _VIEWERS.get(name)
        return self._viewers[cid]

    def _decode(self, cid: int, j: int, in_place: bool = False) -> Any:
        """Decode message ``j`` of channel ``cid``; RecordingError names file, topic, time.

        ``in_place``: a Foxglove image's ``data`` may be a read-only view of the chunk (valid as
        long as the chunk's bytes are referenced: convert or copy it, do not keep it)."""
        m = self._msgs(cid)
        try:
            _, _, payload = self._cache.message(int(m.chunk[j]), int(m.offset[j]))
        except ChunkError as exc:
            raise _FrameError(
                f"{self.path}: {self._where(cid, j)}: chunk at offset {exc.offset} {exc.problem}",
                exc,
            ) from None
        if in_place and (viewer := self._in_place(cid)) is not None:
            msg = viewer(payload)
            if msg is not None:
                return msg
        try:
            return self._decoder(cid)(payload)
        except Exception as exc:  # noqa: BLE001 - protobuf/CDR raise many kinds
            raise RecordingError(
                f"{self.path}: {self._where(cid, j)}: cannot decode the "
                f"{self._schema_name(cid)} message ({type(exc).__name__}: {_one_line(exc)})"
            ) from None

    def _where(self, cid: int, j: int) -> str:
        """``<topic> at log time <t>`` of message ``j`` of channel ``cid`` (for errors)."""
        return f"{self._index.channels[cid].topic} at log time {int(self._msgs(cid).log_time[j])}"

    def _schema_name(self, cid: int) -> str:
        s = self._index.schemas.get(self._index.channels[cid].schema_id)
        return s.name if s else "schemaless"

    def _sniff(self, cid: int) -> ImageTopic:
        """Encoding and size of an image channel from its first readable message."""
        topic, kind, m = self._index.channels[cid].topic, self._kinds[cid], self._msgs(cid)
        problem = "no messages" if len(m) == 0 else None
        tried: set[int] = set()
        for j in range(len(m)):
            chunk = int(m.chunk[j])
            if chunk in tried:
                continue
            tried.add(chunk)
            if len(tried) > 3:
                break
            try:
                msg = self._decode(cid, j)
                if kind == M.RAW:
                    return ImageTopic(cid, topic, kind, msg.encoding, msg.width, msg.height, None)
                img = decode_color_compressed(msg.data, msg.format)
                fmt = compressed_format(msg.format)
                return ImageTopic(cid, topic, kind, fmt, img.shape[1], img.shape[0], None)
            except (RecordingError, ValueError) as exc:
                problem = str(exc)
        return ImageTopic(cid, topic, kind, None, None, None, problem)

    def _listing(self) -> str:
        return ", ".join(t.describe() for t in self._topic_infos()) or "no topics at all"

    def _choose(self, what: str, name: str | None, gt_topics: set[str]) -> int:
        accept = ACCEPT[what]
        if name is not None:
            cid = self._topics.get(name)
            if cid is None:
                raise RecordingError(
                    f"{self.path}: {what} topic {name!r} not found (found: {self._listing()})"
                )
            img = self._images.get(cid)
            if img is None or not accept(img):
                enc = f" with encoding {img.encoding!r}" if img and img.encoding else ""
                raise RecordingError(
                    f"{self.path}: {name}: {self._schema_name(cid)}{enc} is not a {what} image "
                    f"({ACCEPTS[what]})"
                )
            return cid
        cands = [i for i in self._images.values() if i.topic not in gt_topics and accept(i)]
        if not self._index.channels and not self._index.summary_complete:
            raise RecordingError(
                f"{self.path}: truncated recording: no complete chunk in its "
                f"{self._index.size} bytes, nothing to read"
            )
        if not self._images:
            raise RecordingError(f"{self.path}: no image topics; found: {self._listing()}")
        if not cands:
            raise RecordingError(
                f"{self.path}: no {what} image topic ({ACCEPTS[what]}); found: {self._listing()}"
            )
        cands.sort(key=lambda i: image_rank(i, what, len(self._msgs(i.channel_id))))
        best = cands[0]
        if len(cands) > 1:
            self._warn(
                f"{self.path}: several {what} topics ({', '.join(c.topic for c in cands)}); "
                f"using {best.topic} (choose with {'color' if what == 'colour' else what}_topic=)"
            )
        if best.encoding is None:
            self._warn(
                f"{self.path}: {best.topic}: first messages unreadable ({best.problem}); "
                f"taken as the {what} topic by its name"
            )
        return best.channel_id

    def _pair(self) -> None:
        d_t, c_t = self._msgs(self._depth).log_time, self._msgs(self._color).log_time
        tol = self.pair_tolerance_ns
        d_name = self._index.channels[self._depth].topic
        c_name = self._index.channels[self._color].topic
        if len(c_t) == 0 or len(d_t) == 0:
            raise RecordingError(
                f"{self.path}: no frames: {d_name} has {len(d_t)} message(s), "
                f"{c_name} has {len(c_t)}"
            )
        near = nearest(c_t, d_t, tol)
        ok = near >= 0
        if not ok.any():
            raise RecordingError(
                f"{self.path}: no frames: no {c_name} message within {tol / _NS_PER_MS:g} ms of "
                f"any of the {len(d_t)} {d_name} messages (set pair_tolerance_ns)"
            )
        if not ok.all():
            self._warn(
                f"{self.path}: {int((~ok).sum())} of {len(d_t)} {d_name} messages have no "
                f"{c_name} message within {tol / _NS_PER_MS:g} ms; skipped"
            )
        self._d_idx = np.flatnonzero(ok)
        self._c_idx = near[ok]
        self.timestamps_ns: np.ndarray = d_t[self._d_idx].copy()
        self.timestamps_ns.flags.writeable = False

    def _choose_calibration(self, name: str | None) -> int | None:
        cals = [cid for cid in self._topics.values() if self._kinds[cid] == M.CALIBRATION]
        if name is not None:
            cid = self._topics.get(name)
            if cid is None:
                raise RecordingError(
                    f"{self.path}: calibration topic {name!r} not found (found: {self._listing()})"
                )
            if cid not in cals:
                raise RecordingError(
                    f"{self.path}: {name}: {self._schema_name(cid)} is not a camera calibration "
                    "(foxglove.CameraCalibration or sensor_msgs/msg/CameraInfo)"
                )
            return cid
        cals = [c for c in cals if len(self._msgs(c))]
        if not cals:
            return None
        color_name = self._index.channels[self._color].topic
        return min(cals, key=lambda c: calibration_rank(self._index.channels[c].topic, color_name))

    def _init_intrinsics(self, d_img: ImageTopic) -> None:
        self._cal_cache: dict[int, Intrinsics] = {}
        w, h = d_img.width, d_img.height
        if w is None or h is None:
            w, h = self._images[self._color].width, self._images[self._color].height
        self._size = (w, h) if w and h else None
        k = None
        if self._calib is not None:
            topic = self._index.channels[self._calib].topic
            try:
                k = self._calibration_at(0, strict=True)
                self.intrinsics_source = f"calibration topic {topic} (K)"
            except RecordingError as exc:
                self._warn(f"{exc}; using default intrinsics")
        if k is None:
            if self._size is None:
                raise RecordingError(
                    f"{self.path}: {d_img.topic}: image size unknown (first messages unreadable: "
                    f"{d_img.problem})"
                )
            k = Intrinsics.default_for(*self._size)
            if self._calib is None:
                self._warn(
                    f"{self.path}: no calibration topic; using default intrinsics fx=fy="
                    f"{k.fx:g} cx={k.cx:g} cy={k.cy:g} for {k.width}x{k.height}"
                )
            self.intrinsics_source = "default (Intrinsics.default_for; no usable calibration)"
        self.intrinsics: Intrinsics = k
        #: Whether frames may have other intrinsics than the first calibration's.
        self._calib_changes = self._calib is not None and len(self._msgs(self._calib)) > 1

    def _calibration_at(self, j: int, strict: bool = False) -> Intrinsics:
        """Intrinsics from calibration message ``j`` (fitted to the depth image size)."""
        k = self._cal_cache.get(j)
        if k is not None:
            return k
        assert self._calib is not None
        msg = self._decode(self._calib, j)
        topic = self._index.channels[self._calib].topic
        if len(msg.k) != 9 or msg.k[0] <= 0 or msg.k[4] <= 0:
            raise RecordingError(
                f"{self.path}: {topic}: uncalibrated camera (K = {list(msg.k)[:9]})"
            )
        fx, cx, fy, cy = msg.k[0], msg.k[2], msg.k[4], msg.k[5]
        w, h = self._size if self._size else (msg.width, msg.height)
        if msg.width and msg.height and (msg.width, msg.height) != (w, h):
            sx, sy = w / msg.width, h / msg.height
            fx, cx, fy, cy = fx * sx, (cx + 0.5) * sx - 0.5, fy * sy, (cy + 0.5) * sy - 0.5
            if strict:
                self._warn(
                    f"{self.path}: {topic}: calibration is for {msg.width}x{msg.height}, images "
                    f"are {w}x{h}; intrinsics scaled to the image size"
                )
        try:
            k = Intrinsics(fx, fy, cx, cy, int(w), int(h))
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {topic}: {exc}") from None
        self._cal_cache[j] = k
        return k

    def _init_ground_truth(self, labels_topic: str, meta_topic: str) -> None:
        lab = self._topics.get(labels_topic)
        meta = self._topics.get(meta_topic)
        self._gt_labels = lab if lab is not None and self._kinds[lab] == M.RAW else None
        self._gt_meta = meta if meta is not None and self._kinds[meta] == M.TEXT else None
        self._gt_idx = self._nearest(self._gt_labels)
        self._meta_idx = self._nearest(self._gt_meta)
        if (self._meta_idx >= 0).any():
            self._drop_ground_truth_without_meta(labels_topic, meta_topic)
        self.has_ground_truth: bool = bool((self._gt_idx >= 0).any())

    def _drop_ground_truth_without_meta(self, labels_topic: str, meta_topic: str) -> None:
        """In a recording whose writer gives each label image its metadata, a label image
        without it is a frame cut short (a truncated file, a corrupt chunk): its scene kind
        and classes are unknown, so it is not used as ground truth (a complex frame would be
        scored as a simple one). The file is not touched."""
        lost = np.flatnonzero((self._gt_idx >= 0) & (self._meta_idx < 0))
        if not len(lost):
            return
        self._gt_idx = self._gt_idx.copy()
        self._gt_idx[lost] = -1
        first = ", ".join(
            f"frame {i} (log time {int(self.timestamps_ns[i])})" for i in lost[:3]
        ) + (f" and {len(lost) - 3} more" if len(lost) > 3 else "")
        self._warn(
            f"{self.path}: {len(lost)} label image(s) on {labels_topic} have no {meta_topic} "
            f"message (scene kind and classes lost, e.g. a truncated file): {first}; "
            "not used as ground truth"
        )

    def _nearest(self, cid: int | None) -> np.ndarray:
        """For each frame, the message of ``cid`` nearest in time within tolerance, or -1."""
        times = self._msgs(cid).log_time if cid is not None else np.zeros(0, np.int64)
        return nearest(times, self.timestamps_ns, self.pair_tolerance_ns)

    # -- frames --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._d_idx)

    def _check_open(self) -> None:
        if self._fd is None:
            raise RecordingError(f"{self.path}: recording is closed")

    def _index_of(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range ({n} frames)")
        return i % n

    def __getitem__(self, i: int) -> Frame:
        """Frame ``i``; decompresses only the chunk(s) holding it.

        Raises
        ------
        IndexError
            ``i`` out of range.
        RecordingError
            The frame's messages cannot be read (file, topic, log time and problem named).
        """
        self._check_open()
        frame, notes = self._load(self._index_of(int(i)))
        for note in notes:
            warnings.warn(note, RecordingWarning, stacklevel=2)
        return frame

    def _load(self, i: int) -> tuple[Frame, list[str]]:
        dj, cj = int(self._d_idx[i]), int(self._c_idx[i])
        d = self._decode(self._depth, dj, in_place=True)
        c = self._decode(self._color, cj, in_place=True)
        t = int(self.timestamps_ns[i])
        try:
            depth = decode_depth(d.data, d.width, d.height, d.step, d.encoding, d.bigendian)
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {self._where(self._depth, dj)}: {exc}") from None
        try:
            if isinstance(c, M.CompressedImageMsg):
                rgb = decode_color_compressed(c.data, c.format)
            else:
                in_place = isinstance(c.data, memoryview)
                rgb = decode_color_raw(c.data, c.width, c.height, c.step, c.encoding, copy=in_place)
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {self._where(self._color, cj)}: {exc}") from None
        if rgb.shape[:2] != depth.shape:
            c_topic = self._index.channels[self._color].topic
            d_topic = self._index.channels[self._depth].topic
            raise RecordingError(
                f"{self.path}: frame {i} at log time {t}: colour {c_topic} is "
                f"{rgb.shape[1]}x{rgb.shape[0]} but depth {d_topic} is "
                f"{depth.shape[1]}x{depth.shape[0]}"
            )
        k = self.intrinsics
        if self._calib_changes or k.shape != depth.shape:
            k = self._intrinsics_for(t, depth.shape)
        notes = []
        # depth is never negative or NaN, so "some pixel > 0" is "some pixel non-zero", which
        # OpenCV answers from the first non-zero pixel instead of a pass over the whole image
        if not cv2.hasNonZero(depth):
            notes.append(
                f"{self.path}: {self._where(self._depth, dj)}: depth image has no valid pixel"
            )
        frame = Frame(rgb, depth, k, t, key=f"{self._key_prefix}#{i}")
        return frame, notes

    def _intrinsics_for(self, t: int, shape: tuple[int, int]) -> Intrinsics:
        k = self.intrinsics
        if self._calib_changes:
            cal_t = self._msgs(self._calib).log_time
            j = max(int(np.searchsorted(cal_t, t, side="right")) - 1, 0)
            try:
                k = self._calibration_at(j)
            except RecordingError:
                k = self.intrinsics
        if k.shape != shape:
            h, w = shape
            sx, sy = w / k.width, h / k.height
            k = Intrinsics(
                k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5, w, h
            )
        return k

    def frames(
        self,
        start: int = 0,
        stop: int | None = None,
        *,
        on_error: Literal["warn", "raise"] = "warn",
    ) -> Iterator[Frame]:
        """Frames ``start`` .. ``stop - 1`` in order, decoded ahead in worker threads.

        A frame that cannot be read is skipped with a :class:`RecordingWarning` (one per
        unreadable chunk, naming its offset), or raises with ``on_error="raise"``.
        """
        self._check_open()
        if on_error not in ("warn", "raise"):
            raise ValueError(f"`on_error` {on_error!r} is not one of ('warn', 'raise')")
        warned_chunks: set[int] = set()
        for i, frame, notes, err in self._iter_loaded(
            range(*slice(start, stop).indices(len(self)))
        ):
            if err is not None:
                if on_error == "raise":
                    raise err
                if isinstance(err, _FrameError):
                    if err.chunk_offset in warned_chunks:
                        continue
                    warned_chunks.add(err.chunk_offset)
                    msg = f"{err.chunk}; its frames are skipped"
                else:
                    msg = f"{err}; frame {i} skipped"
                warnings.warn(msg, RecordingWarning, stacklevel=2)
                continue
            for note in notes:
                warnings.warn(note, RecordingWarning, stacklevel=2)
            yield frame

    def _iter_loaded(
        self, indices: range
    ) -> Iterator[tuple[int, Any, list[str], Exception | None]]:
        def job(i: int):  # noqa: ANN202
            try:
                frame, notes = self._load(i)
                return i, frame, notes, None
            except RecordingError as exc:
                return i, None, [], exc

        if self._workers == 1:
            for i in indices:
                yield job(i)
            return
        # Each task is one chunk's frames (those whose last message is in it): the worker that
        # takes it decompresses the chunk (zstd/lz4, the ISA-L CRC, libjpeg-turbo, OpenCV and
        # numpy release the GIL) and decodes its frames, so the chunk's bytes stay in that
        # core's cache and two cores never wait for one decompression thread.
        frame_pos, split = self._chunk_schedule(indices)
        groups = [
            g[j : j + _TASK_FRAMES].tolist()  # many small frames a chunk: several tasks
            for g in np.split(np.arange(len(indices)), np.flatnonzero(np.diff(frame_pos)) + 1)
            for j in range(0, len(g), _TASK_FRAMES)
        ]

        def task(ks: list[int]):  # noqa: ANN202
            # A frame split across two chunks goes last: its other chunk is likely being
            # decompressed by another worker right now.
            done = {k: job(indices[k]) for k in sorted(ks, key=lambda k: bool(split[k]))}
            return [done[k] for k in ks]

        pool = ThreadPoolExecutor(max_workers=self._workers, thread_name_prefix="wastseg-decode")
        try:
            ahead = self._workers + 1
            window: deque = deque(pool.submit(task, g) for g in groups[:ahead])
            g_next = len(window)
            while window:
                fut = window.popleft()
                if g_next < len(groups):
                    window.append(pool.submit(task, groups[g_next]))
                    g_next += 1
                yield from fut.result()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def _chunk_schedule(self, indices: range) -> tuple[np.ndarray, np.ndarray]:
        """For each frame of ``indices``: the position of the last chunk it needs in the order
        the chunks are first needed, and whether its colour and depth are in different chunks."""
        sel = np.asarray(indices, dtype=np.int64)
        cd = self._msgs(self._depth).chunk[self._d_idx[sel]]
        cc = self._msgs(self._color).chunk[self._c_idx[sel]]
        both = np.stack([cd, cc], axis=1).ravel()
        pos = {c: n for n, c in enumerate(dict.fromkeys(int(c) for c in both if c >= 0))}
        frame_pos = np.array(
            [max(pos.get(int(a), 0), pos.get(int(b), 0)) for a, b in zip(cd, cc, strict=True)],
            dtype=np.int64,
        )
        return frame_pos, cd != cc

    def index_at(self, t_ns: int) -> int:
        """Index of the frame nearest in time to ``t_ns``."""
        ts = self.timestamps_ns
        j = int(np.clip(np.searchsorted(ts, t_ns), 1, len(ts) - 1)) if len(ts) > 1 else 0
        if j > 0 and abs(int(ts[j - 1]) - t_ns) <= abs(int(ts[j]) - t_ns):
            j -= 1
        return j

    # -- ground truth --------------------------------------------------------------------------
    def ground_truth(self, i: int) -> GroundTruth | None:
        """Ground truth of frame ``i``, or None when the frame has none.

        Raises
        ------
        RecordingError
            The label image or its metadata cannot be read.
        """
        self._check_open()
        i = self._index_of(int(i))
        j = int(self._gt_idx[i])
        if j < 0:
            return None
        msg = self._decode(self._gt_labels, j)
        topic = self._index.channels[self._gt_labels].topic
        t = int(self._msgs(self._gt_labels).log_time[j])
        try:
            labels = decode_labels(msg.data, msg.width, msg.height, msg.step, msg.encoding)
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {topic} at log time {t}: {exc}") from None
        meta = self._meta(i)
        try:
            return GroundTruth(labels, meta.get("classes", {}), meta.get("scene_kind", "simple"))
        except (ValueError, TypeError, AttributeError) as exc:
            raise RecordingError(f"{self.path}: {topic} at log time {t}: {exc}") from None

    def _meta(self, i: int) -> dict[str, Any]:
        j = int(self._meta_idx[i])
        if j < 0:
            return {}
        text = self._decode(self._gt_meta, j)
        try:
            return M.parse_json_object(text)
        except ValueError as exc:
            topic = self._index.channels[self._gt_meta].topic
            t = int(self._msgs(self._gt_meta).log_time[j])
            raise RecordingError(
                f"{self.path}: {topic} at log time {t}: bad JSON ({exc})"
            ) from None

    @cached_property
    def scene_kinds(self) -> list[str | None]:
        """Scene kind of every frame's ground truth (None: no ground truth or unreadable)."""
        out: list[str | None] = [None] * len(self)
        if not self.has_ground_truth:
            return out
        stored = self._index.metadata.get(GT_METADATA_NAME, {}).get("scene_kinds")
        by_time: dict[int, str] | None = None
        if stored is not None:
            try:
                by_time = {int(t): str(k) for t, k in json.loads(stored)}
            except (ValueError, TypeError):
                by_time = None
        meta_t = self._msgs(self._gt_meta).log_time if self._gt_meta is not None else None
        for i in np.flatnonzero(self._gt_idx >= 0):
            j = int(self._meta_idx[i])
            if j < 0:
                out[i] = "simple"  # labels without metadata: the GroundTruth default
                continue
            if by_time is not None and int(meta_t[j]) in by_time:
                kind = by_time[int(meta_t[j])]
            else:
                try:
                    kind = self._meta(int(i)).get("scene_kind")
                except RecordingError:
                    kind = None
            out[i] = kind if kind in SCENE_KINDS else None
        return out

    def belt_indices(self) -> list[int]:
        """Indices of the frames whose ground truth says ``scene_kind == "belt"``."""
        return [i for i, k in enumerate(self.scene_kinds) if k == "belt"]

    # -- checking ------------------------------------------------------------------------------
    def check(self) -> list[str]:
        """Decode every frame and its ground truth; one line per problem found (may be [])."""
        self._check_open()
        problems = list(self.warnings)
        seen_chunks: set[int] = set()
        for i, _frame, notes, err in self._iter_loaded(range(len(self))):
            problems.extend(notes)
            if isinstance(err, _FrameError):
                if err.chunk_offset not in seen_chunks:
                    seen_chunks.add(err.chunk_offset)
                    problems.append(str(err.chunk))
            elif err is not None:
                problems.append(f"frame {i}: {err}")
            if self._gt_idx[i] >= 0:
                try:
                    self.ground_truth(i)
                except _FrameError as exc:
                    if exc.chunk_offset not in seen_chunks:
                        seen_chunks.add(exc.chunk_offset)
                        problems.append(str(exc.chunk))
                except RecordingError as exc:
                    problems.append(f"frame {i}: {exc}")
        return problems

    # -- info ----------------------------------------------------------------------------------
    def _topic_infos(self) -> list[TopicInfo]:
        idx = self._index
        out = []
        for topic, cid in sorted(self._topics.items()):
            ch = idx.channels[cid]
            schema = idx.schemas.get(ch.schema_id)
            img = getattr(self, "_images", {}).get(cid)
            out.append(
                TopicInfo(
                    topic=topic,
                    schema=schema.name if schema else "",
                    schema_encoding=schema.encoding if schema else "",
                    message_encoding=ch.message_encoding,
                    message_count=len(self._msgs(cid)),
                    kind=self._kinds.get(cid) if hasattr(self, "_kinds") else None,
                    image_encoding=img.encoding if img else None,
                    width=img.width if img else None,
                    height=img.height if img else None,
                )
            )
        return out

    @cached_property
    def info(self) -> RecordingInfo:
        idx = self._index
        starts = [int(m.log_time[0]) for m in idx.messages.values() if len(m)]
        ends = [int(m.log_time[-1]) for m in idx.messages.values() if len(m)]
        start, end = (min(starts), max(ends)) if starts else (None, None)
        counts: dict[str, int] = {k: 0 for k in SCENE_KINDS}
        for k in self.scene_kinds:
            if k is not None:
                counts[k] += 1
        topic = idx.channels
        return RecordingInfo(
            path=str(self.path),
            size_bytes=idx.size,
            profile=idx.header.profile,
            library=idx.header.library,
            compressions=idx.compressions,
            chunk_count=len(idx.chunks),
            start_ns=start,
            end_ns=end,
            duration_s=(end - start) / NS_PER_S if start is not None else 0.0,
            topics=tuple(self._topic_infos()),
            color_topic=topic[self._color].topic,
            depth_topic=topic[self._depth].topic,
            calibration_topic=topic[self._calib].topic if self._calib is not None else None,
            frame_count=len(self),
            width=self.intrinsics.width,
            height=self.intrinsics.height,
            intrinsics=self.intrinsics,
            intrinsics_source=self.intrinsics_source,
            has_ground_truth=self.has_ground_truth,
            ground_truth_frames=int((self._gt_idx >= 0).sum()),
            scene_kind_counts=counts if self.has_ground_truth else {},
            summary_complete=idx.summary_complete,
            chunks_skipped=tuple(sorted(set(idx.chunks_skipped) | set(self._bad_chunks()))),
        )

    def _bad_chunks(self) -> list[int]:
        return [self._index.chunks[i].start for i in self._cache.failed]

    # -- closing -------------------------------------------------------------------------------
    def close(self, _os_close: Callable[[int], None] = os.close) -> None:
        """Release the file. Further access raises RecordingError."""
        # os.close bound at definition: at interpreter exit a module-level Recording is
        # collected after the os module's globals are cleared
        fd, self._fd = self._fd, None
        if fd is not None:
            _os_close(fd)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_fd", None) is not None:
            self.close()

    def __repr__(self) -> str:
        state = "closed" if self._fd is None else f"{len(self)} frames"
        return f"<Recording {str(self.path)!r} ({state})>"


def _raw_in_place(payload: memoryview) -> M.RawImageMsg | None:
    v = raw_image_view(payload)
    # data: a memoryview where RawImageMsg says bytes (both are buffers to every decoder)
    return None if v is None else M.RawImageMsg(v[0], v[1], v[2], v[3], False, v[4])  # type: ignore[arg-type]


def _compressed_in_place(payload: memoryview) -> M.CompressedImageMsg | None:
    v = compressed_image_view(payload)
    return None if v is None else M.CompressedImageMsg(v[0], v[1])  # type: ignore[arg-type]


#: Schema name -> in-place reader of its payloads (Foxglove protobuf images).
_VIEWERS: Final = {
    "foxglove.RawImage": _raw_in_place,
    "foxglove.CompressedImage": _compressed_in_place,
}


class _FrameError(RecordingError):
    """A frame is unreadable because its chunk is (``chunk``: that chunk's error)."""

    def __init__(self, message: str, chunk: ChunkError) -> None:
        super().__init__(message)
        self.chunk = chunk
        self.chunk_offset = chunk.offset


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def open_recording(
    path: str | os.PathLike[str],
    *,
    color_topic: str | None = None,
    depth_topic: str | None = None,
    calibration_topic: str | None = None,
    pair_tolerance_ns: int = 20_000_000,
    **options: Any,
) -> Recording:
    """Open an MCAP recording of RGB-D frames.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    color_topic, depth_topic, calibration_topic : str, optional
        Topic names; by default found by schema and image encoding.
    pair_tolerance_ns : int
        Colour and depth messages further apart than this are not paired.
    **options
        ``gt_labels_topic``, ``gt_meta_topic`` (ground-truth topics, defaults of
        :class:`~wastseg.io.writer.Topics`), ``workers`` (decode threads of
        :meth:`Recording.frames`).

    Returns
    -------
    Recording
        Also a context manager.

    Raises
    ------
    RecordingError
        The file is empty, not MCAP, unreadable, has no colour or depth image topic, a named
        topic does not exist, colour and depth differ in size, or no frame can be paired.
    """
    return Recording(
        path,
        color_topic=color_topic,
        depth_topic=depth_topic,
        calibration_topic=calibration_topic,
        pair_tolerance_ns=pair_tolerance_ns,
        **options,
    )
