"""Parameters of every pipeline stage, with the metadata studio builds its sliders from.

:class:`Params` is a frozen dataclass of per-stage frozen dataclasses. Every field is declared
with :func:`param`, which records its allowed range, slider step, unit and a one-line help; the
range is enforced when an instance is built, so a ``Params`` that exists is valid. Params load
from and save to TOML (one table per stage); an unknown key or an out-of-range value is a
:class:`~wastseg.errors.ParamsError` that names the key and the allowed range.

Examples
--------
>>> p = Params().replace("relabel.w_lab", 2.0)
>>> p.relabel.w_lab
2.0
>>> Params.from_toml_str("[ambiguous]\\nscore_threshold = 0.5").ambiguous.score_threshold
0.5
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from wastseg.errors import ParamsError

#: Keys of the per-field metadata dictionary.
META_KEYS: Final = ("min", "max", "step", "unit", "help", "choices")


def param(
    default: Any,
    *,
    help: str,
    min: float | None = None,
    max: float | None = None,
    step: float | None = None,
    unit: str = "",
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a parameter field with its range and documentation.

    Parameters
    ----------
    default : bool, int, float or str
        The default value; its type is the field's type.
    help : str
        One line shown as the slider's hint.
    min, max : float, optional
        Inclusive range for numeric fields.
    step : float, optional
        Slider step (defaults to 1 for ints and (max - min) / 100 for floats).
    unit : str
        Display unit, e.g. ``"mm"``, ``"px"``.
    choices : tuple of str, optional
        Allowed values of a string field.
    """
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        if min is None or max is None:
            raise TypeError("numeric parameters need min and max")
        if step is None:
            step = 1 if isinstance(default, int) else (max - min) / 100.0
    meta = {"min": min, "max": max, "step": step, "unit": unit, "help": help, "choices": choices}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class FieldSpec:
    """Everything a GUI needs to build the control of one parameter."""

    stage: str
    name: str
    type: type
    default: Any
    min: float | None
    max: float | None
    step: float | None
    unit: str
    help: str
    choices: tuple[str, ...] | None

    @property
    def key(self) -> str:
        """Dotted key, e.g. ``"relabel.w_lab"``."""
        return f"{self.stage}.{self.name}"


class StageParams:
    """Mixin of the per-stage dataclasses: validates every field against its metadata."""

    #: Name of the stage table in TOML and of the folder in studio; set by subclasses.
    STAGE: str = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _check(self.STAGE, f, value))

    @classmethod
    def specs(cls) -> list[FieldSpec]:
        out = []
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            m = f.metadata
            out.append(
                FieldSpec(
                    stage=cls.STAGE,
                    name=f.name,
                    type=type(f.default),
                    default=f.default,
                    min=m.get("min"),
                    max=m.get("max"),
                    step=m.get("step"),
                    unit=m.get("unit", ""),
                    help=m.get("help", ""),
                    choices=m.get("choices"),
                )
            )
        return out


def _check(stage: str, f: dataclasses.Field, value: Any) -> Any:
    key = f"{stage}.{f.name}"
    kind = type(f.default)
    m = f.metadata
    if kind is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ParamsError(f"{key}: expected a string, got {value!r}")
        if m.get("choices") and value not in m["choices"]:
            raise ParamsError(f"{key}: {value!r} is not one of {', '.join(m['choices'])}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{key}: expected a number, got {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise ParamsError(f"{key}: expected an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    lo, hi = m.get("min"), m.get("max")
    if not (lo <= value <= hi):
        unit = f" {m['unit']}" if m.get("unit") else ""
        raise ParamsError(f"{key}: {value} is outside the allowed range [{lo}, {hi}]{unit}")
    return value


# --------------------------------------------------------------------------------------------
# The stages. Defaults are the product's defaults; `paper` preset below is the paper's method.
# Every interpretation of the paper is recorded in docs/algorithm.md.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BackgroundParams(StageParams):
    """Foreground from depth: adaptive GMM of the empty belt, or a RANSAC support plane.

    Fields marked "(training)" only change how :func:`wastseg.background.fit_gmm` learns a
    model; the others are read when a frame is classified. See docs/algorithm.md,
    "Background model".
    """

    STAGE = "background"
    mode: str = param("gmm", choices=("gmm", "plane"), help="belt model: learned GMM, or a plane")
    n_mixtures: int = param(3, min=1, max=5, help="Gaussians per pixel (paper: K = 3) (training)")
    history: int = param(
        200, min=1, max=10000, unit="frames", help="learning rate 1/min(n, history) (training)"
    )
    match_sigma: float = param(
        3.0,
        min=1.0,
        max=6.0,
        step=0.1,
        unit="sigma",
        help="a depth joins a Gaussian this close (training)",
    )
    init_sigma_mm: float = param(
        5.0, min=0.5, max=50.0, step=0.5, unit="mm", help="spread of a new Gaussian (training)"
    )
    complexity_prior: float = param(
        0.05, min=0.0, max=0.5, step=0.01, help="Zivkovic's c_T: prunes weak Gaussians (training)"
    )
    background_ratio: float = param(
        0.9, min=0.5, max=1.0, step=0.01, help="heaviest Gaussians up to this weight are belt"
    )
    threshold_sigma: float = param(
        4.0, min=1.0, max=12.0, step=0.1, unit="sigma", help="foreground beyond this many sigma"
    )
    min_height_mm: float = param(
        8.0, min=0.0, max=100.0, step=0.5, unit="mm", help="foreground at least this far above belt"
    )
    low_height_mm: float = param(
        4.0,
        min=0.0,
        max=100.0,
        step=0.5,
        unit="mm",
        help="hysteresis: pixels this high join a blob that reaches min_height",
    )
    min_sigma_mm: float = param(
        1.0, min=0.1, max=20.0, step=0.1, unit="mm", help="floor on a pixel's belt spread"
    )
    local_refit: bool = param(
        True, help="measure height against the belt re-fitted round each blob"
    )
    refit_ring_px: int = param(
        16, min=2, max=100, unit="px", help="local refit: width of the belt ring round a blob"
    )
    refit_max_mm: float = param(
        25.0, min=0.0, max=100.0, step=0.5, unit="mm", help="local refit: largest belt offset"
    )
    max_hole_px: int = param(
        1000, min=0, max=20000, unit="px", help="fill depth-less holes up to this size in a blob"
    )
    edge_refine: bool = param(
        True, help="boundary: cut a blob where a blurred depth step reaches its midpoint"
    )
    edge_alpha: float = param(
        0.5, min=0.1, max=0.9, step=0.05, help="boundary: the edge sits at this share of the step"
    )
    edge_blur_px: float = param(
        0.9, min=0.0, max=3.0, step=0.1, unit="px", help="boundary: sensor's depth blur (sigma)"
    )
    edge_band_px: int = param(
        2, min=1, max=5, unit="px", help="boundary: widest strip the step test may cut"
    )
    rim_fill: bool = param(
        True, help="boundary: depth-less rim pixels join a blob by neighbours and shadow geometry"
    )
    rim_px: int = param(
        3, min=1, max=10, unit="px", help="boundary: depth-less pixels this close to a blob"
    )
    notch_fill: bool = param(
        True,
        help="boundary: a thick depth-less region on one blob's edge, outlined more by the blob "
        "than by the belt and not its projector shadow, joins it (beyond the paper)",
    )
    notch_min_share: float = param(
        0.5,
        min=0.0,
        max=0.95,
        step=0.05,
        help="boundary: a notch's outline is its blob's for more than this share",
    )
    notch_max_px: int = param(
        4500,
        min=1,
        max=100000,
        unit="px",
        help="boundary: largest depth-less region taken as a notch",
    )
    dropout_fill: bool = param(
        False,
        help="boundary: depth-less regions on a blob's edge join it where their colour is the "
        "blob's rather than the belt's",
    )
    dropout_radius_px: int = param(
        16, min=2, max=50, unit="px", help="boundary: ring that gives the blob and belt colours"
    )
    dropout_max_px: int = param(
        1500, min=1, max=100000, unit="px", help="boundary: largest depth-less region looked at"
    )
    dropout_min_contrast: float = param(
        5.0,
        min=0.0,
        max=100.0,
        step=0.5,
        unit="LAB",
        help="boundary: least colour difference between blob and belt to decide by colour",
    )
    projector_side: str = param(
        "right",
        choices=("right", "left", "none"),
        help="boundary: projector's side of the depth camera (shadows fall on the other)",
    )
    baseline_m: float = param(
        0.075, min=0.0, max=0.5, step=0.005, unit="m", help="boundary: projector-camera baseline"
    )
    plane_distance_mm: float = param(
        6.0, min=0.5, max=50.0, step=0.5, unit="mm", help="RANSAC inlier distance (plane mode)"
    )
    plane_seed: int = param(0, min=0, max=2**31 - 1, help="RANSAC random seed (plane mode)")
    open_px: int = param(1, min=0, max=10, unit="px", help="opening radius of the foreground mask")
    min_area_px: int = param(
        150,
        min=0,
        max=20000,
        unit="px",
        help="drop smaller local masks (unless raised: min_raised_area_px)",
    )
    min_raised_area_px: int = param(
        40,
        min=0,
        max=20000,
        unit="px",
        help="keep smaller local masks down to this size whose median height reaches "
        "min_raised_height_mm (0 = off)",
    )
    min_raised_height_mm: float = param(
        20.0,
        min=0.0,
        max=500.0,
        step=0.5,
        unit="mm",
        help="median height that keeps a local mask smaller than min_area_px",
    )
    depthless_min_px: int = param(
        100,
        min=0,
        max=20000,
        unit="px",
        help="a depth-less region this large (after an opening), away from every blob, where "
        "the belt model saw depth, is an object (0 = off; GMM mode)",
    )
    depthless_max_px: int = param(
        20000,
        min=1,
        max=1000000,
        unit="px",
        help="largest depth-less region taken as an object",
    )


@dataclass(frozen=True)
class SlicParams(StageParams):
    """SLIC superpixels on each local mask's crop (LAB + depth), masked to the local mask."""

    STAGE = "slic"
    px_per_superpixel: int = param(
        20, min=10, max=2000, unit="px", help="superpixel count = local-mask area / this"
    )
    compactness: float = param(
        10.0, min=0.1, max=100.0, step=0.1, help="SLIC compactness (higher = more regular)"
    )
    sigma: float = param(
        1.0, min=0.0, max=5.0, step=0.1, unit="px", help="pre-smoothing of the crop"
    )
    depth_weight: float = param(
        1.0,
        min=0.0,
        max=10.0,
        step=0.1,
        unit="LAB/mm",
        help="depth channel beside LAB in SLIC: LAB units per mm (paper: 0, colour only)",
    )
    max_iter: int = param(5, min=1, max=50, help="SLIC iterations (converges in ~5)")


@dataclass(frozen=True)
class EdgeParams(StageParams):
    """Depth edge map E_m and inner edges (Eq. 1-2)."""

    STAGE = "edges"
    method: str = param(
        "step",
        choices=("sobel", "step"),
        help="sobel: gradient magnitude (paper); step: metric depth step with hysteresis",
    )
    threshold_mm_per_px: float = param(
        5.0, min=0.5, max=100.0, step=0.5, unit="mm/px", help="gradient threshold (sobel)"
    )
    step_mm: float = param(
        12.0, min=1.0, max=200.0, step=0.5, unit="mm", help="depth step across 3 px (step method)"
    )
    step_low_mm: float = param(
        6.0, min=0.5, max=200.0, step=0.5, unit="mm", help="hysteresis low step (step method)"
    )
    noise_sigmas: float = param(
        3.0,
        min=0.0,
        max=10.0,
        step=0.1,
        unit="sigma",
        help="threshold at least this many noise sigma",
    )
    smooth_px: float = param(
        1.0, min=0.0, max=5.0, step=0.1, unit="px", help="depth smoothing before step/crease"
    )
    step_radius_px: int = param(
        2, min=1, max=8, unit="px", help="step method: compare depth r and 2r px either side"
    )
    contour_k: int = param(
        0,
        min=0,
        max=10,
        unit="px",
        help="k of Eq. 1: contour dilated by 2k+1 (paper preset: 2; step edges skip the rim)",
    )
    normal_edges: bool = param(True, help="add edges at surface-normal discontinuities")
    normal_angle_deg: float = param(
        50.0, min=5.0, max=90.0, step=1.0, unit="deg", help="normal discontinuity angle"
    )
    normal_radius_px: int = param(
        3, min=1, max=10, unit="px", help="surface slopes measured r px either side"
    )
    normal_radius_adapt: bool = param(
        True,
        help="widen the crease radius on a coarse sensor, so that one depth step of its "
        "quantisation cannot make a crease (beyond the paper)",
    )
    step_adapt: bool = param(
        True,
        help="raise the step detector's strong level above the sensor's own depth step on a "
        "coarse sensor, so that one step of its quantisation is no edge (beyond the paper)",
    )
    concave_only: bool = param(True, help="normal edges only where the surface is concave")
    thin: bool = param(
        True, help="step/crease edges: keep only maxima along their direction (1-2 px lines)"
    )


@dataclass(frozen=True)
class AmbiguousParams(StageParams):
    """Borderline superpixels, expansion and the importance score (Eq. 3-6)."""

    STAGE = "ambiguous"
    max_expansions: int = param(4, min=0, max=10, help="x runs 0..this (paper: 4)")
    min_part_superpixels: int = param(
        4, min=1, max=50, help="an effective part has at least this many superpixels (paper: 7)"
    )
    score_threshold: float = param(
        0.4, min=0.0, max=1.0, step=0.01, help="accept a region when its score >= C (paper: 0.4)"
    )
    score_form: str = param(
        "exponent",
        choices=("exponent", "multiplier"),
        help="Eq. 6 read as (1 - |B|/|M|)^y (exponent) or (1 - |B|/|M|)*y (multiplier)",
    )
    shrink: bool = param(
        True, help="also try shrinking a borderline region that swallowed the blob"
    )
    rim_close: bool = param(
        False, help="grow a region along the blob's rim first (closes an edge's open ends)"
    )
    min_edge_px: int = param(
        1, min=1, max=100, unit="px", help="inner-edge pixels that make a borderline superpixel"
    )
    joint: bool = param(
        True,
        help="also evaluate a mask's rejected regions together (an outline broken into pieces)",
    )


@dataclass(frozen=True)
class RelabelParams(StageParams):
    """Pixel relabeling of ambiguous regions by weighted distance (Eq. 7-8)."""

    STAGE = "relabel"
    w_lab: float = param(4.0, min=0.0, max=10.0, step=0.1, help="weight of the LAB distance")
    w_depth: float = param(
        6.0, min=0.0, max=10.0, step=0.1, help="weight of the depth distance (paper: 3)"
    )
    w_xy: float = param(3.0, min=0.0, max=10.0, step=0.1, help="weight of the image distance")
    lab_scale: float = param(10.0, min=0.1, max=100.0, step=0.1, help="LAB units per unit distance")
    depth_scale_mm: float = param(
        10.0, min=0.1, max=100.0, step=0.1, unit="mm", help="depth per unit distance"
    )
    normalisation: str = param(
        "fixed",
        choices=("fixed", "region"),
        help="fixed: SLIC-style scales; region: each term divided by its spread in the region",
    )
    new_body_px: int = param(
        80,
        min=0,
        max=5000,
        unit="px",
        help="edge-bounded ambiguous pieces this big become objects (0 = off, the paper)",
    )
    new_body_step_mm: float = param(
        10.0,
        min=0.0,
        max=100.0,
        step=0.5,
        unit="mm",
        help="ambiguous pieces this far in depth from the body they would join become objects "
        "(0 = off)",
    )
    new_body_lab: float = param(
        12.0,
        min=0.0,
        max=100.0,
        step=0.5,
        unit="LAB",
        help="ambiguous pieces this far in colour from the body they would join (and beyond its "
        "own spread) become objects (0 = off)",
    )
    new_body_lab_spread: float = param(
        2.0,
        min=0.0,
        max=10.0,
        step=0.1,
        unit="sigma",
        help="colour test: also more than this many times the body's own colour spread (a "
        "textured body keeps its patterns)",
    )


@dataclass(frozen=True)
class RefineParams(StageParams):
    """Reassign isolated fragments to the label of most of their neighbours."""

    STAGE = "refine"
    min_fragment_px: int = param(
        40, min=0, max=5000, unit="px", help="fragments smaller than this join a neighbour"
    )
    keep_piece_px: int = param(
        80,
        min=0,
        max=5000,
        unit="px",
        help="a piece cut off from the rest of its label, this big, is an object of its own "
        "(0 = off: it joins a neighbour, the paper)",
    )
    edge_piece_max_px: int = param(
        400,
        min=0,
        max=100000,
        unit="px",
        help="a piece that depth edges cut off a segment, smaller than this, on the segment's "
        "rim or at another height, is an object of its own (0 = off; beyond the paper)",
    )
    edge_piece_min_px: int = param(
        10, min=1, max=5000, unit="px", help="smallest edge piece that becomes an object"
    )
    edge_piece_rim_share: float = param(
        0.15,
        min=0.0,
        max=1.0,
        step=0.05,
        help="an edge piece is on the rim when more than this share of a 2 px ring round it "
        "is background (1 = rim test off)",
    )
    edge_piece_step_mm: float = param(
        15.0,
        min=0.0,
        max=500.0,
        step=0.5,
        unit="mm",
        help="an edge piece this far above or below the segment beside it is another object "
        "(0 = height test off)",
    )
    merge_surfaces: bool = param(
        True,
        help="join touching segments whose common boundary crosses no depth edge, step or "
        "crease: one surface (beyond the paper)",
    )
    merge_max_edge_share: float = param(
        0.4,
        min=0.0,
        max=1.0,
        step=0.05,
        help="one surface: share of the common boundary on depth edges, at most",
    )
    merge_max_step_mm: float = param(
        5.0,
        min=0.0,
        max=100.0,
        step=0.5,
        unit="mm",
        help="one surface: median depth step across the common boundary, at most",
    )
    merge_max_angle_deg: float = param(
        30.0,
        min=0.0,
        max=90.0,
        step=1.0,
        unit="deg",
        help="one surface: angle between the two sides' planes along the boundary, at most",
    )
    wall_max_offset_mm: float = param(
        4.0,
        min=0.0,
        max=50.0,
        step=0.5,
        unit="mm",
        help="side faces: a segment whose points lie, seen from above, within this of its "
        "neighbour's edge is that neighbour's side (0 = off; beyond the paper)",
    )
    wall_lean: float = param(
        0.2,
        min=0.0,
        max=1.0,
        step=0.05,
        help="side faces: a side that hangs from its top's edge to the belt may reach this much "
        "further out per mm below the edge (0 = the fixed offset only)",
    )
    wall_lean_max_mm: float = param(
        100.0,
        min=0.0,
        max=1000.0,
        step=5.0,
        unit="mm",
        help="side faces: no lean below a top higher than this above the belt (a top on a pile: "
        "below its edge lies what it rests on); set it above your tallest single object",
    )
    wall_max_px: int = param(
        1500, min=0, max=100000, unit="px", help="side faces: largest segment taken as a side"
    )
    split_necks: bool = param(
        True,
        help="cut a piece off a segment where its outline pinches along inner edges or "
        "ambiguous pixels (beyond the paper)",
    )
    neck_min_depth_px: float = param(
        3.0, min=0.5, max=50.0, step=0.5, unit="px", help="depth of each concave point of a neck"
    )
    neck_max_ratio: float = param(
        1.3,
        min=0.1,
        max=5.0,
        step=0.05,
        help="neck length / sqrt(area of the piece it cuts off), at most",
    )
    neck_min_support: float = param(
        0.8,
        min=0.0,
        max=1.0,
        step=0.05,
        help="share of the cut on inner edges or ambiguous pixels, at least",
    )
    neck_min_piece_px: int = param(
        100, min=1, max=100000, unit="px", help="smallest piece a neck cut takes off"
    )
    neck_max_piece_px: int = param(
        2000, min=1, max=1000000, unit="px", help="largest piece a neck cut takes off"
    )
    join_occluded: bool = param(
        True,
        help="join two collinear parts of an object that another object lies across "
        "(beyond the paper)",
    )
    join_min_px: int = param(
        500, min=1, max=1000000, unit="px", help="smallest part that is joined"
    )
    join_max_angle_deg: float = param(
        12.0, min=0.0, max=90.0, step=0.5, unit="deg", help="largest angle between the parts' axes"
    )
    join_max_step_mm: float = param(
        8.0,
        min=0.0,
        max=500.0,
        step=0.5,
        unit="mm",
        help="largest depth step between the facing ends",
    )
    join_min_above_mm: float = param(
        10.0,
        min=0.0,
        max=500.0,
        step=0.5,
        unit="mm",
        help="the object in the gap lies at least this far above the parts' surface",
    )
    hidden_max_gap_ratio: float = param(
        0.6,
        min=0.0,
        max=10.0,
        step=0.05,
        help="hidden middles: two apart segments on one plane whose convex hull's gap lies "
        "under higher objects join when the gap is at most this share of their pixels "
        "(0 = off; beyond the paper)",
    )
    hidden_min_px: int = param(
        150, min=1, max=1000000, unit="px", help="hidden middles: smallest segment joined"
    )


STAGE_CLASSES: Final = (
    BackgroundParams,
    SlicParams,
    EdgeParams,
    AmbiguousParams,
    RelabelParams,
    RefineParams,
)


@dataclass(frozen=True)
class Params:
    """All parameters of the pipeline, one frozen dataclass per stage."""

    background: BackgroundParams = field(default_factory=BackgroundParams)
    slic: SlicParams = field(default_factory=SlicParams)
    edges: EdgeParams = field(default_factory=EdgeParams)
    ambiguous: AmbiguousParams = field(default_factory=AmbiguousParams)
    relabel: RelabelParams = field(default_factory=RelabelParams)
    refine: RefineParams = field(default_factory=RefineParams)

    # -- introspection ------------------------------------------------------------------------
    @staticmethod
    def specs() -> list[FieldSpec]:
        """Metadata of every field, stage by stage, in declaration order."""
        return [s for cls in STAGE_CLASSES for s in cls.specs()]

    def get(self, key: str) -> Any:
        stage, name = _split_key(key)
        return getattr(getattr(self, stage), name)

    def items(self) -> Iterator[tuple[str, Any]]:
        for s in self.specs():
            yield s.key, self.get(s.key)

    # -- changing -----------------------------------------------------------------------------
    def replace(self, key: str, value: Any) -> Params:
        """A copy with one field changed (validated)."""
        return self.update({key: value})

    def update(self, changes: Mapping[str, Any]) -> Params:
        """A copy with several ``"stage.name": value`` changes applied (validated)."""
        by_stage: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            stage, name = _split_key(key)
            by_stage.setdefault(stage, {})[name] = value
        return Params(
            **{
                cls.STAGE: dataclasses.replace(
                    getattr(self, cls.STAGE), **by_stage.get(cls.STAGE, {})
                )
                for cls in STAGE_CLASSES
            }
        )

    def diff(self, other: Params | None = None) -> dict[str, tuple[Any, Any]]:
        """`{key: (base value, this value)}` for each field that differs (base: defaults)."""
        base = other if other is not None else Params()
        return {k: (base.get(k), v) for k, v in self.items() if base.get(k) != v}

    # -- TOML ---------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {cls.STAGE: dataclasses.asdict(getattr(self, cls.STAGE)) for cls in STAGE_CLASSES}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "params") -> Params:
        """Build from ``{stage: {name: value}}``; missing keys keep their defaults."""
        changes: dict[str, Any] = {}
        stages = {c.STAGE: c for c in STAGE_CLASSES}
        for stage, table in data.items():
            if stage not in stages:
                raise ParamsError(f"{source}: unknown stage [{stage}] (known: {', '.join(stages)})")
            if not isinstance(table, Mapping):
                raise ParamsError(f"{source}: [{stage}] must be a table")
            names = {f.name for f in dataclasses.fields(stages[stage])}
            for name, value in table.items():
                if name not in names:
                    raise ParamsError(
                        f"{source}: unknown key {stage}.{name} (known: {', '.join(sorted(names))})"
                    )
                changes[f"{stage}.{name}"] = value
        try:
            return cls().update(changes)
        except ParamsError as exc:
            raise ParamsError(f"{source}: {exc}") from None

    def to_toml(self, *, only_changed: bool = False) -> str:
        """TOML text, one table per stage (``only_changed``: just the fields off the defaults)."""
        changed = self.diff() if only_changed else None
        lines: list[str] = []
        for cls in STAGE_CLASSES:
            rows = [
                f"{s.name} = {_toml_value(self.get(s.key))}"
                for s in cls.specs()
                if changed is None or s.key in changed
            ]
            if rows:
                lines += ([""] if lines else []) + [f"[{cls.STAGE}]", *rows]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml_str(cls, text: str, *, source: str = "params") -> Params:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParamsError(f"{source}: not valid TOML ({exc})") from None
        data.pop("preset", None)
        return cls.from_dict(data, source=source)

    @classmethod
    def load(cls, path: str | Path) -> Params:
        """Read a TOML preset. Raises ParamsError naming the file and the key."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ParamsError(f"{p}: cannot read ({exc.strerror or exc})") from None
        return cls.from_toml_str(text, source=str(p))

    def save(self, path: str | Path) -> Path:
        """Write as TOML (atomically: temp file + rename)."""
        p = Path(path)
        tmp = p.with_name(f".{p.name}.tmp")
        tmp.write_text(self.to_toml(), encoding="utf-8")
        tmp.replace(p)
        return p

    @classmethod
    def preset(cls, name: str) -> Params:
        """A named preset: ``default`` (the product's) or ``paper`` (the paper as written)."""
        if name not in PRESETS:
            raise ParamsError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
        return cls().update(PRESETS[name])


def _split_key(key: str) -> tuple[str, str]:
    stage, _, name = key.partition(".")
    stages = {c.STAGE: c for c in STAGE_CLASSES}
    if stage not in stages or name not in {f.name for f in dataclasses.fields(stages[stage])}:
        raise ParamsError(f"unknown parameter {key!r}")
    return stage, name


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


#: The paper's method as written (§3), with the readings of DESIGN §5 that the text needs.
PAPER_PRESET: Final[dict[str, Any]] = {
    "background.local_refit": False,
    "background.low_height_mm": 8.0,
    "background.edge_refine": False,
    "background.rim_fill": False,
    "background.notch_fill": False,
    "background.min_raised_area_px": 0,
    "background.depthless_min_px": 0,
    "slic.depth_weight": 0.0,
    "edges.method": "sobel",
    "edges.normal_edges": False,
    "edges.contour_k": 2,
    "ambiguous.min_part_superpixels": 7,
    "ambiguous.shrink": False,
    "ambiguous.joint": False,
    "relabel.w_depth": 3.0,
    "relabel.new_body_px": 0,
    "relabel.new_body_step_mm": 0.0,
    "relabel.new_body_lab": 0.0,
    "refine.keep_piece_px": 0,
    "refine.merge_surfaces": False,
    "refine.wall_max_offset_mm": 0.0,
    "refine.edge_piece_max_px": 0,
    "refine.split_necks": False,
    "refine.join_occluded": False,
    "refine.hidden_max_gap_ratio": 0.0,
}

PRESETS: Final[dict[str, dict[str, Any]]] = {"default": {}, "paper": PAPER_PRESET}
