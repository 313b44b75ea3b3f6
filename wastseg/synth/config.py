"""Configuration of the synthetic belt scenes: camera, belt, objects, sensor, appearance.

Every number the generator uses lives here, with its unit, so a scene is reproduced from
``(seed, index, kind, SynthConfig)`` alone. The reasons for the defaults are in
``docs/formats.md`` ("Synthetic scenes").
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import astuple, dataclass, fields
from pathlib import Path

from wastseg.errors import WastsegError
from wastseg.types import Intrinsics

#: Frame rate of the simulated sensor (timestamps are ``t0 + i / FPS``).
FPS = 30


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of the simulated Xtion-like camera, the dusty belt and the objects.

    Lengths in metres unless the name says ``_mm`` or ``_px``; angles in degrees.
    Frozen and hashable, so generated belt textures can be cached per ``(seed, config)``.
    """

    # -- camera (colour registered to depth, one set of intrinsics) -----------------------------
    width: int = 640
    height: int = 480
    fx: float = 570.3
    fy: float = 570.3
    cx: float = 319.5
    cy: float = 239.5
    camera_height: float = 1.2  # optical centre above the unloaded belt, m
    camera_tilt_deg: tuple[float, float] = (0.6, -0.4)  # rotation about camera x, y (mounting)
    t0_ns: int = 1_700_000_000_000_000_000  # timestamp of frame 0

    # -- structured-light depth sensor ------------------------------------------------------------
    baseline: float = 0.075  # projector offset along +x of the camera, m
    subpixel: int = 8  # disparity quantised to 1/subpixel px
    noise_corr_px: float = 0.045  # temporal correlated disparity noise (std, px)
    noise_corr_len_px: float = 7.0  # its correlation length (Gaussian sigma, px)
    noise_white_px: float = 0.03  # per-pixel disparity noise (std, px)
    noise_static_px: float = 0.025  # fixed per-sensor disparity distortion (std, px)
    smear_sigma_px: float = 0.9  # correlation-window blur of disparity (a step spans ~3 px)
    edge_dropout_px: float = 0.9  # disparity range in a 5x5 window above which pixels may drop
    hole_fraction: float = 0.0012  # random small holes, share of pixels
    dark_dropout_albedo: float = 0.07  # IR-dark surfaces below this albedo drop out
    patch_probability: float = 0.12  # chance per object of a specular / wet dropout patch
    invalid_border_px: tuple[int, int, int, int] = (8, 0, 0, 0)  # left, right, top, bottom
    min_range: float = 0.5  # m
    max_range: float = 3.5  # m

    # -- belt and frame ----------------------------------------------------------------------------
    belt_half_width: float = 0.58  # inner faces of the skirt rails at x = +-this, m
    rail_height: float = 0.10  # skirt rail top above the belt, m
    rail_thickness: float = 0.012  # m
    frame_depth: float = 0.06  # outer frame below the belt level, m
    relief_mm: float = 0.8  # soil relief (std), mm
    gravel_density: float = 0.007  # gravel grains per pixel of belt
    vibration_offset_mm: float = 0.6  # frame-to-frame global belt offset (std), mm
    vibration_wave_mm: float = 0.7  # amplitude of each low-frequency belt wave, mm
    sag_max_mm: float = 10.0  # saturation of the belt sag under load, mm
    sag_ref_kg_m2: float = 60.0  # smoothed load that gives tanh(1) of sag_max
    sag_spread: float = 0.06  # Gaussian spread of load by the belt, m
    idler_stiffening: float = 0.6  # sag reduction over the idler roller (0..1)

    # -- objects -----------------------------------------------------------------------------------
    simple_count: tuple[int, int] = (2, 6)
    complex_count: tuple[int, int] = (4, 12)
    class_weights: tuple[float, float, float] = (0.45, 0.35, 0.20)  # stone, brick, wood
    stone_size: tuple[float, float] = (0.04, 0.15)  # longest axis, m
    brick_size: tuple[float, float, float] = (0.215, 0.102, 0.065)  # m
    brick_half_probability: float = 0.35
    wood_length: tuple[float, float] = (0.25, 0.60)
    wood_width: tuple[float, float] = (0.04, 0.10)
    wood_thickness: tuple[float, float] = (0.015, 0.03)
    min_gap: float = 0.025  # simple scenes: clearance between object outlines on the belt, m
    grid_cell: float = 0.0025  # placement height-map cell, m
    # ground truth: a labeler does not outline an occluded object of which only a sliver shows;
    # fragments under this many visible pixels (~5 cm2 at 1.2 m) stay 0 (unlabeled)
    min_visible_px: int = 120

    # -- appearance --------------------------------------------------------------------------------
    dust: tuple[float, float] = (0.5, 0.75)  # per-object share of belt colour mixed in
    ambient: float = 0.32
    diffuse: float = 0.8
    vignetting: float = 0.28  # brightness loss in the corners
    color_noise: float = 2.2  # sensor noise (std, 8-bit levels)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if f.name in ("camera_tilt_deg", "t0_ns"):
                continue
            if any(x < 0 for x in vals):
                raise ValueError(f"SynthConfig.{f.name} must be non-negative, got {v}")
        for name in ("fx", "fy", "camera_height", "baseline", "grid_cell", "belt_half_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SynthConfig.{name} must be positive, got {getattr(self, name)}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"SynthConfig image size must be positive ({self.width}x{self.height})"
            )
        if self.subpixel < 1:
            raise ValueError(f"SynthConfig.subpixel must be >= 1, got {self.subpixel}")
        for name in ("simple_count", "complex_count"):
            lo, hi = getattr(self, name)
            if not 1 <= lo <= hi:
                raise ValueError(f"SynthConfig.{name} must satisfy 1 <= min <= max, got {(lo, hi)}")
        if sum(self.class_weights) <= 0:
            raise ValueError(f"SynthConfig.class_weights must not all be 0: {self.class_weights}")

    @property
    def intrinsics(self) -> Intrinsics:
        """Intrinsics shared by the colour and the registered depth image."""
        return Intrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    @classmethod
    def load(cls, path: str | Path) -> SynthConfig:
        """Read a TOML file of field overrides (``camera_height = 1.3``, ``dust = [0.6, 0.8]``):
        a sensor, belt or object mix other than the default one.

        Raises
        ------
        WastsegError
            One line naming the file and the key: unreadable file, bad TOML, an unknown field,
            a value of the wrong type or length, or one that the checks above reject.
        """
        p = Path(path)
        try:
            raw = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise WastsegError(f"{p}: cannot read ({exc.strerror or exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise WastsegError(f"{p}: not valid TOML ({exc})") from None
        defaults = cls()
        known = {f.name: getattr(defaults, f.name) for f in fields(cls)}
        values = {}
        for key, value in raw.items():
            if key not in known:
                raise WastsegError(f"{p}: unknown synthetic-scene setting {key!r}")
            values[key] = _coerce(p, key, value, known[key])
        try:
            return cls(**values)
        except ValueError as exc:
            raise WastsegError(f"{p}: {exc}") from None

    def digest(self) -> str:
        """Short stable hash of every field (goes into frame keys, so caches tell configs apart)."""
        return hashlib.sha1(repr(astuple(self)).encode()).hexdigest()[:10]


def _coerce(path: Path, key: str, value: object, default: object) -> object:
    """``value`` as the type of the field's default (ints stay ints, tuples keep their length)."""
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            raise WastsegError(f"{path}: {key} must be a list of {len(default)} numbers")
        return tuple(_coerce(path, key, v, d) for v, d in zip(value, default, strict=True))
    if isinstance(default, bool) or isinstance(value, bool):
        raise WastsegError(f"{path}: {key} must be a number, got {value!r}")
    if isinstance(default, int):
        if not isinstance(value, int):
            raise WastsegError(f"{path}: {key} must be an integer, got {value!r}")
        return value
    if not isinstance(value, int | float):
        raise WastsegError(f"{path}: {key} must be a number, got {value!r}")
    return float(value)
