"""The invariant every join of the refinement keeps (imported by test modules, as
``edges_reference`` is)."""

from __future__ import annotations

import numpy as np


def assert_coarsens(labels: np.ndarray, out: np.ndarray) -> None:
    """``out`` only joins segments of ``labels``: the background is kept, every input segment
    lies in one output segment, and labels are only ever replaced by smaller ones."""
    assert np.array_equal(out > 0, labels > 0)
    assert (out <= labels).all()
    for j in np.unique(labels[labels > 0]):
        assert np.unique(out[labels == j]).size == 1
