"""The segmentation pipeline: one table of stages, run with an optional stage cache.

``STAGES`` declares every stage once: its name, its pure function, the :class:`Params` field it
reads, the named values it takes and the named values it gives. :func:`run` walks the table;
with a :class:`~wastseg.cache.StageCache`, a stage whose key -- (its name, its parameters, the
keys of its inputs; the frame's and the model's keys at the root) -- is cached is not run, so
moving a relabel weight re-runs relabel, refine and objects only. Results with and without the
cache are identical: stage functions are deterministic and their array outputs are read-only.

Stage order and data flow::

    frame, model -> foreground -> local_masks -> superpixels  \\
                                     \\-> depth_edges -> inner_edges -> ambiguous -> relabel
                                                                      -> refine -> objects

Examples
--------
>>> import numpy as np
>>> from wastseg.background import fit_gmm
>>> from wastseg.types import Frame, Intrinsics
>>> k = Intrinsics.default_for(80, 60)
>>> rgb = np.full((60, 80, 3), 100, np.uint8)
>>> belt = np.full((60, 80), 1.2, np.float32)
>>> model = fit_gmm([Frame(rgb, belt, k, i) for i in range(5)], Params().background)
>>> scene = belt.copy(); scene[15:45, 10:40] = 1.15; scene[15:45, 40:70] = 1.12
>>> result = run(Frame(rgb, scene, k, 0, key="two-boxes"), model)
>>> int(result.labels.max())
2
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from wastseg.ambiguous import Ambiguity, CandidateRegion, ambiguous_regions
from wastseg.background import foreground
from wastseg.cache import MISSING, StageCache, stage_key
from wastseg.edges import depth_edges, inner_edges
from wastseg.labels import nonzero_box
from wastseg.necks import SUPPORT_RADIUS_PX, neck_support
from wastseg.objects import ObjectInstance, objects
from wastseg.params import Params
from wastseg.pieces import RIM_RING_PX
from wastseg.relabel import refine, relabel
from wastseg.superpixels import Superpixels, superpixels
from wastseg.types import MM_PER_M, Frame

#: Layer names every result carries (2-D arrays of the frame's shape).
LAYERS = (
    "foreground",
    "height",
    "local_masks",
    "superpixels",
    "depth_edges",
    "inner_edges",
    "borderline",
    "ambiguous",
    "bodies",
    "relabeled",
    "labels",
)


@dataclass(frozen=True)
class Stage:
    """One row of the stage table.

    Attributes
    ----------
    name : str
    func : callable
        ``func(*inputs, params) -> tuple`` of the outputs, in order (``params`` omitted when
        ``params`` is None).
    params : str or None
        The :class:`Params` field the stage reads.
    inputs : tuple of str
        Names of the values it reads: ``"frame"``, ``"model"`` or outputs of earlier stages.
    outputs : tuple of str
        Names of the values it gives; those in :data:`LAYERS` become image layers.
    """

    name: str
    func: Callable[..., tuple[Any, ...]]
    params: str | None
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def _foreground(frame: Frame, model: Any, p: Any) -> tuple[Any, ...]:
    fg = foreground(frame, model, p)
    # the local masks' box, found once for the three stages that crop to it
    return fg.mask, fg.height_mm, fg.local_masks, nonzero_box(fg.local_masks, 0)


def _superpixels(frame: Frame, local_masks: np.ndarray, box: Any, p: Any) -> tuple[Any, ...]:
    sp = superpixels(frame.rgb, frame.depth, local_masks, p, box=box)
    return sp, sp.labels


def _depth_edges(frame: Frame, local_masks: np.ndarray, box: Any, p: Any) -> tuple[Any, ...]:
    return (depth_edges(frame.depth, local_masks, frame.intrinsics, p, box=box),)


def _inner_edges(edges: np.ndarray, local_masks: np.ndarray, box: Any, p: Any) -> tuple[Any, ...]:
    return (inner_edges(edges, local_masks, p, box=box),)


def _ambiguous(sp: Superpixels, inner: np.ndarray, p: Any) -> tuple[Any, ...]:
    amb = ambiguous_regions(sp, inner, p)
    return amb, amb.borderline, amb.ambiguous, amb.bodies, amb.regions


def _relabel(sp: Superpixels, amb: Ambiguity, inner: np.ndarray, p: Any) -> tuple[Any, ...]:
    return (relabel(sp, amb, p, inner_edges=inner),)


def _refine(
    frame: Frame,
    sp: Superpixels,
    relabeled: np.ndarray,
    edges: np.ndarray,
    inner: np.ndarray,
    ambiguous: np.ndarray,
    height: np.ndarray,
    p: Any,
) -> tuple[Any, ...]:
    # refine works on the labels' box: the neck support (edges dilated by SUPPORT_RADIUS_PX),
    # the edge pieces' rim ring (RIM_RING_PX) and depth are needed there only. The relabeled
    # image is 0 outside the superpixels' box (bodies and relabel write there only), so only
    # that box is scanned for it.
    box = nonzero_box(relabeled, max(SUPPORT_RADIUS_PX, RIM_RING_PX), within=sp.box)
    if box is None:
        out = refine(relabeled, p)
        return out, nonzero_box(out, 0)
    crop = (slice(box[0], box[1]), slice(box[2], box[3]))
    support = neck_support(inner[crop], ambiguous[crop]) if p.split_necks else None
    need_depth = (
        p.join_occluded
        or p.edge_piece_max_px > 0
        or p.merge_surfaces
        or p.wall_max_offset_mm > 0
        or p.hidden_max_gap_ratio > 0
    )
    depth_mm = frame.depth[crop] * MM_PER_M if need_depth else None
    out = np.zeros(relabeled.shape, np.int32)
    k = frame.intrinsics
    focal = 0.5 * (k.fx + k.fy)
    camera = (k.fx, k.fy, k.cx - box[2], k.cy - box[0])
    height_mm = height[crop] if p.wall_max_offset_mm > 0 and p.wall_lean > 0 else None
    out[crop] = refine(relabeled[crop], p, support, depth_mm, edges[crop], focal, camera, height_mm)
    # the final labels' box (objects crops to it), found within the box refine worked on
    return out, nonzero_box(out, 0, within=box)


def _objects(frame: Frame, labels: np.ndarray, box: Any) -> tuple[Any, ...]:
    return (objects(labels, frame.depth, frame.intrinsics, box=box),)


#: The pipeline, in execution order.
STAGES: tuple[Stage, ...] = (
    Stage(
        "foreground",
        _foreground,
        "background",
        ("frame", "model"),
        ("foreground", "height", "local_masks", "local_box"),
    ),
    Stage(
        "superpixels",
        _superpixels,
        "slic",
        ("frame", "local_masks", "local_box"),
        ("sp", "superpixels"),
    ),
    Stage(
        "depth_edges",
        _depth_edges,
        "edges",
        ("frame", "local_masks", "local_box"),
        ("depth_edges",),
    ),
    Stage(
        "inner_edges",
        _inner_edges,
        "edges",
        ("depth_edges", "local_masks", "local_box"),
        ("inner_edges",),
    ),
    Stage(
        "ambiguous",
        _ambiguous,
        "ambiguous",
        ("sp", "inner_edges"),
        ("amb", "borderline", "ambiguous", "bodies", "regions"),
    ),
    Stage("relabel", _relabel, "relabel", ("sp", "amb", "inner_edges"), ("relabeled",)),
    Stage(
        "refine",
        _refine,
        "refine",
        ("frame", "sp", "relabeled", "depth_edges", "inner_edges", "ambiguous", "height"),
        ("labels", "labels_box"),
    ),
    Stage("objects", _objects, None, ("frame", "labels", "labels_box"), ("objects",)),
)

STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)


@dataclass(frozen=True, eq=False)
class PipelineResult:
    """Everything one run produced.

    Attributes
    ----------
    layers : Mapping[str, ndarray]
        Read-only (H, W) images named in :data:`LAYERS`: ``foreground`` bool, ``height``
        float32 mm (NaN unknown), ``local_masks`` int32, ``superpixels`` int32, ``depth_edges``
        and ``inner_edges`` bool, ``borderline`` int32 candidate-region id, ``ambiguous``
        bool, ``bodies`` int32, ``relabeled`` int32 (before refinement), ``labels`` int32
        consecutive 1..N, 0 = background.
    regions : tuple of CandidateRegion
        Every candidate borderline region with its score, steps and reason.
    objects : tuple of ObjectInstance
        One per label.
    superpixels : Superpixels
        Superpixel features and adjacency (studio's inspector reads them).
    timings_ms : dict[str, float]
        Wall time per stage (0.0 for a stage served from the cache) and ``"total"``.
    ran : tuple of str
        Stages actually computed in this run, in order.
    params : Params
    frame_key : str
    """

    layers: Mapping[str, np.ndarray]
    regions: tuple[CandidateRegion, ...]
    objects: tuple[ObjectInstance, ...]
    superpixels: Superpixels
    timings_ms: dict[str, float]
    ran: tuple[str, ...]
    params: Params
    frame_key: str

    @property
    def labels(self) -> np.ndarray:
        """(H, W) int32 final instance labels, 1..N, 0 = background."""
        return self.layers["labels"]


def run(
    frame: Frame,
    model: Any,
    params: Params | None = None,
    cache: StageCache | None = None,
) -> PipelineResult:
    """Segment one frame: every stage of :data:`STAGES` in order.

    Parameters
    ----------
    frame : Frame
    model : GmmModel, PlaneModel or None
        Background model (:mod:`wastseg.background`); None fits a plane to the frame and
        needs ``params.background.mode == "plane"``.
    params : Params, optional
        Defaults to ``Params()``.
    cache : StageCache, optional
        Stage outputs are looked up and stored here.

    Returns
    -------
    PipelineResult

    Raises
    ------
    TypeError
        If ``frame``, ``params`` or ``cache`` has the wrong type.
    BackgroundError
        From the foreground stage (model and frame sizes differ, no model in gmm mode).
    """
    if not isinstance(frame, Frame):
        raise TypeError(f"`frame` must be a Frame, got {type(frame).__name__}")
    params = Params() if params is None else params
    if not isinstance(params, Params):
        raise TypeError(f"`params` must be Params, got {type(params).__name__}")
    if cache is not None and not isinstance(cache, StageCache):
        raise TypeError(f"`cache` must be a StageCache, got {type(cache).__name__}")
    fkey = frame_key(frame)
    values: dict[str, Any] = {"frame": frame, "model": model}
    keys: dict[str, str] = {"frame": "frame:" + fkey, "model": "model:" + model_key(model)}
    timings: dict[str, float] = {}
    ran: list[str] = []
    t_all = time.perf_counter()
    for st in STAGES:
        p = getattr(params, st.params) if st.params else None
        key = stage_key(st.name, p, tuple(keys[i] for i in st.inputs))
        out = cache.get(key) if cache is not None else MISSING
        if out is MISSING:
            t0 = time.perf_counter()
            args = [values[i] for i in st.inputs] + ([p] if st.params else [])
            out = tuple(_freeze(v) for v in st.func(*args))
            timings[st.name] = (time.perf_counter() - t0) * 1000.0
            ran.append(st.name)
            if cache is not None:
                cache.put(key, out)
        else:
            timings[st.name] = 0.0
        for name, v in zip(st.outputs, out, strict=True):
            values[name] = v
            keys[name] = key + ":" + name
    timings["total"] = (time.perf_counter() - t_all) * 1000.0
    return PipelineResult(
        layers=MappingProxyType({n: values[n] for n in LAYERS}),
        regions=values["regions"],
        objects=values["objects"],
        superpixels=values["sp"],
        timings_ms=timings,
        ran=tuple(ran),
        params=params,
        frame_key=fkey,
    )


def frame_key(frame: Frame) -> str:
    """``frame.key``, or a digest of its pixels and intrinsics when the key is empty."""
    if frame.key:
        return frame.key
    h = hashlib.sha1(repr(frame.intrinsics).encode())
    h.update(np.ascontiguousarray(frame.depth).tobytes())
    h.update(np.ascontiguousarray(frame.rgb).tobytes())
    return "sha1:" + h.hexdigest()


def model_key(model: Any) -> str:
    """The background model's content key (``model.key``); ``"none"`` for no model."""
    if model is None:
        return "none"
    key = getattr(model, "key", None)
    if not isinstance(key, str) or not key:
        raise TypeError(f"`model` must have a string `key` (got {type(model).__name__})")
    return key


def _freeze(v: Any) -> Any:
    if isinstance(v, np.ndarray) and v.flags.writeable:
        v = v.view()
        v.flags.writeable = False
    return v
