"""Segmentation metrics (DESIGN §8): the paper's Eq. 9, the OSD/OCID overlap and boundary
P/R/F with Hungarian matching, %75, per-object error kinds, and the per-object measures by
object size.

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
from wastseg.metrics.sizes import COCO_AREA_BOUNDS, SizeClass, by_size, parse_size_bounds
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
    "COCO_AREA_BOUNDS",
    "CI_LEVEL",
    "ERROR_KINDS",
    "REF_BOUNDARY_TOL_PX",
    "FrameMetrics",
    "ObjectScore",
    "SizeClass",
    "Summary",
    "bootstrap_ci",
    "bootstrap_delta_ci",
    "by_size",
    "default_boundary_tol",
    "evaluate_frame",
    "paper_precision",
    "parse_size_bounds",
    "summarize",
    "summarize_groups",
]
