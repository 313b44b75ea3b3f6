"""Segmentation metrics (DESIGN §8): the paper's Eq. 9, the OSD/OCID overlap and boundary
P/R/F with Hungarian matching, %75, and per-object error kinds.

Inputs are (H, W) integer instance-id images (0 = background / unlabeled) and an optional
bool ``valid`` mask. Every measure, its formula and matching rule: ``docs/metrics.md``.
"""

from __future__ import annotations

from wastseg.metrics._core import REF_BOUNDARY_TOL_PX, default_boundary_tol
from wastseg.metrics.frame import (
    ERROR_KINDS,
    FrameMetrics,
    ObjectScore,
    evaluate_frame,
    paper_precision,
)
from wastseg.metrics.summary import (
    CI_FIELDS,
    CI_LEVEL,
    Summary,
    bootstrap_ci,
    bootstrap_delta_ci,
    summarize,
    summarize_groups,
)

__all__ = [
    "CI_FIELDS",
    "CI_LEVEL",
    "ERROR_KINDS",
    "REF_BOUNDARY_TOL_PX",
    "FrameMetrics",
    "ObjectScore",
    "Summary",
    "bootstrap_ci",
    "bootstrap_delta_ci",
    "default_boundary_tol",
    "evaluate_frame",
    "paper_precision",
    "summarize",
    "summarize_groups",
]
