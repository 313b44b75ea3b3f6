"""The message index read from the summary (per-chunk message-index records merged into one
array per channel) is the index a scan of the data section finds, message for message."""

from __future__ import annotations

import os

import numpy as np

from wastseg.io import write_recording
from wastseg.io._mcap_index import McapIndex, _read_header, _scan, build_index


def test_summary_index_equals_the_scanned_index_and_points_at_each_message(tmp_path, frames):
    path = tmp_path / "many_chunks.mcap"
    write_recording(path, frames, chunk_size=2048)  # several chunks
    fd = os.open(path, os.O_RDONLY)
    try:
        fast = build_index(path, fd)
        assert fast.summary_complete and len(fast.chunks) >= 3
        header, data_start = _read_header(path, fd, fast.size)
        scanned = McapIndex(path=path, size=fast.size, header=header)
        _scan(scanned, fd, data_start)
        assert sorted(fast.messages) == sorted(scanned.messages)
        for cid, m in fast.messages.items():
            s = scanned.messages[cid]
            for a, b in ((m.log_time, s.log_time), (m.chunk, s.chunk), (m.offset, s.offset)):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert np.all(np.diff(m.log_time) >= 0)
        depth = next(c for c, ch in fast.channels.items() if ch.topic.endswith("depth/image"))
        m = fast.messages[depth]
        assert m.log_time.tolist() == [f.timestamp_ns for f in frames]
        assert len(set(m.chunk.tolist())) > 1  # the frames really are spread over chunks
    finally:
        os.close(fd)
