from __future__ import annotations

import os
from pathlib import Path

import pytest

from wastseg.io import open_recording


def test_close_works_while_the_interpreter_tears_os_down(
    small_recording: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # At interpreter exit a script's Recording can be collected after the os module's
    # globals are set to None; __del__ -> close() then printed "Exception ignored in ...
    # TypeError: 'NoneType' object is not callable" (seen with scripts that keep a recording
    # in a module global). This is that state, on purpose.
    rec = open_recording(small_recording)
    fd = rec._fd
    os.fstat(fd)  # open
    monkeypatch.setattr(os, "close", None)
    rec.close()
    monkeypatch.undo()
    with pytest.raises(OSError):
        os.fstat(fd)  # really closed
    rec.close()  # twice is fine
