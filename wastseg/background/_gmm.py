"""Zivkovic's adaptive Gaussian mixture of the empty belt's depth, per pixel, in numpy.

The update is the one of Zivkovic (ICPR 2004) and Zivkovic & van der Heijden (PRL 2006), the
algorithm behind OpenCV's ``BackgroundSubtractorMOG2``, vectorised over the image and with one
change that matters for depth: a pixel without a measurement (depth 0) is not a sample. It
neither trains nor decays the pixel's mixture, and each pixel keeps its own sample count, so
its learning rate ``1 / min(n, history)`` follows its own observations.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from wastseg.errors import BackgroundError
from wastseg.params import BackgroundParams
from wastseg.types import MM_PER_M, Frame

#: ``format`` entry of a saved model; bump ``_VERSION`` when the layout changes.
_FORMAT: Final = "wastseg.gmm"
_VERSION: Final = 1
#: Largest variance a component may grow to, as a multiple of the initial variance (MOG2: 5).
_VAR_MAX_FACTOR: Final = 5.0


#: The :class:`~wastseg.params.BackgroundParams` fields that :func:`fit_gmm` reads: a model is
#: fitted with them, and changing one means fitting it again. The other background fields act
#: on the foreground of each frame with the model as it is (so a tuner may search them).
FIT_FIELDS: Final = (
    "n_mixtures",
    "history",
    "match_sigma",
    "init_sigma_mm",
    "complexity_prior",
    "min_sigma_mm",
)


@dataclass(frozen=True, eq=False)
class GmmModel:
    """Per-pixel mixture of K Gaussians on depth in millimetres (the empty belt).

    Components are stored heaviest first. A pixel whose weights are all 0 was never observed
    (invalid depth in every training frame); it has no belt and is never foreground by itself.

    Attributes
    ----------
    weights : (K, H, W) float32 ndarray
        Mixing weights, summing to 1 at observed pixels and 0 at unobserved ones. Read-only.
    means_mm : (K, H, W) float32 ndarray
        Component means, depth in millimetres. Read-only.
    vars_mm2 : (K, H, W) float32 ndarray
        Component variances, mm^2. Read-only.
    n_frames : int
        Number of frames the model was trained on.

    Examples
    --------
    >>> import numpy as np
    >>> from wastseg.types import Frame, Intrinsics
    >>> k = Intrinsics.default_for(8, 6)
    >>> belt = [Frame(np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 1.2, np.float32), k, i)
    ...         for i in range(5)]
    >>> model = fit_gmm(belt, BackgroundParams())
    >>> round(float(model.mean_depth()[0, 0]), 4), model.shape
    (1.2, (6, 8))
    """

    weights: np.ndarray
    means_mm: np.ndarray
    vars_mm2: np.ndarray
    n_frames: int
    _cache: dict[Any, Any] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("weights", "means_mm", "vars_mm2"):
            a = np.asarray(getattr(self, name))
            if a.ndim != 3 or a.dtype != np.float32:
                raise BackgroundError(
                    f"`{name}` must be (K, H, W) float32, got {a.shape} {a.dtype}"
                )
            if a.shape[0] < 1 or a.shape[1] < 1 or a.shape[2] < 1:
                raise BackgroundError(f"`{name}` (shape {a.shape}) is empty")
            if not np.isfinite(a).all():
                raise BackgroundError(f"`{name}` contains NaN or infinite values")
            arrays[name] = a
        shapes = {n: a.shape for n, a in arrays.items()}
        if len(set(shapes.values())) != 1:
            raise BackgroundError(f"model arrays differ in shape: {shapes}")
        w = arrays["weights"]
        if (w < 0).any() or (w > 1.0001).any():
            raise BackgroundError("`weights` must lie in [0, 1]")
        if (arrays["vars_mm2"][w > 0] <= 0).any():
            raise BackgroundError("`vars_mm2` must be positive where a component has weight")
        if int(self.n_frames) < 0:
            raise BackgroundError(f"`n_frames` must be >= 0, got {self.n_frames}")
        for name, a in arrays.items():
            a = a.view()
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        object.__setattr__(self, "n_frames", int(self.n_frames))

    # -- shape and identity -----------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the images the model describes."""
        return self.weights.shape[1:]  # type: ignore[return-value]

    @property
    def n_mixtures(self) -> int:
        """K, the number of components per pixel."""
        return int(self.weights.shape[0])

    @property
    def key(self) -> str:
        """Content digest (hex), stable across save/load; for stage caches."""
        if "key" not in self._cache:
            h = hashlib.sha1(f"{_FORMAT}:{_VERSION}:{self.n_frames}".encode())
            for a in (self.weights, self.means_mm, self.vars_mm2):
                h.update(str(a.shape).encode())
                h.update(np.ascontiguousarray(a).tobytes())
            self._cache["key"] = h.hexdigest()
        return self._cache["key"]

    def observed(self) -> np.ndarray:
        """(H, W) bool: pixels with a learned belt (valid depth in some training frame)."""
        return self.weights.sum(axis=0) > 0

    # -- showing itself ---------------------------------------------------------------------
    def mean_depth(self) -> np.ndarray:
        """Depth of the dominant (heaviest) component.

        Returns
        -------
        (H, W) float32 ndarray
            Metres; 0 where the pixel was never observed.
        """
        k = np.argmax(self.weights, axis=0)[None]
        mm = np.take_along_axis(self.means_mm, k, axis=0)[0]
        return np.where(self.observed(), mm / np.float32(MM_PER_M), 0).astype(np.float32)

    def spread(self) -> np.ndarray:
        """Standard deviation of the dominant component.

        Returns
        -------
        (H, W) float32 ndarray
            Millimetres; 0 where the pixel was never observed.
        """
        k = np.argmax(self.weights, axis=0)[None]
        var = np.take_along_axis(self.vars_mm2, k, axis=0)[0]
        return np.where(self.observed(), np.sqrt(var), 0).astype(np.float32)

    # -- persistence ------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the model as ``.npz`` (atomically: temp file + rename).

        Parameters
        ----------
        path : str or Path
            Target file; conventionally ending in ``.npz``.

        Returns
        -------
        Path
            The written file.
        """
        p = Path(path)
        tmp = p.with_name(f".{p.name}.tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                format=np.array(_FORMAT),
                version=np.array(_VERSION),
                n_frames=np.array(self.n_frames, dtype=np.int64),
                weights=self.weights,
                means_mm=self.means_mm,
                vars_mm2=self.vars_mm2,
            )
        tmp.replace(p)
        return p

    @classmethod
    def load(cls, path: str | Path) -> GmmModel:
        """Read a model written by :meth:`save`.

        Raises
        ------
        BackgroundError
            The file cannot be read, is not a wastseg GMM, has another version, or its arrays
            are missing or inconsistent (the message names the file and the entry).
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except OSError as exc:
            raise BackgroundError(f"{p}: cannot read ({exc.strerror or exc})") from None
        except (ValueError, EOFError) as exc:
            raise BackgroundError(f"{p}: not an .npz background model ({exc})") from None
        if str(data.get("format", "")) != _FORMAT:
            raise BackgroundError(f"{p}: not a wastseg GMM background model (no format entry)")
        if int(data.get("version", -1)) != _VERSION:
            raise BackgroundError(
                f"{p}: model version {int(data.get('version', -1))} (this wastseg reads {_VERSION})"
            )
        missing = [k for k in ("weights", "means_mm", "vars_mm2", "n_frames") if k not in data]
        if missing:
            raise BackgroundError(f"{p}: missing entries {missing}")
        try:
            return cls(data["weights"], data["means_mm"], data["vars_mm2"], int(data["n_frames"]))
        except BackgroundError as exc:
            raise BackgroundError(f"{p}: {exc}") from None


def fit_gmm(frames: Iterable[Frame], p: BackgroundParams) -> GmmModel:
    """Learn the per-pixel adaptive GMM of the empty belt from its depth frames.

    Each valid depth sample ``x`` (mm) of a pixel with ``n`` samples so far updates its mixture
    with learning rate ``a = 1 / min(n, p.history)``: the heaviest component within
    ``p.match_sigma`` sigma owns the sample (``o = 1``); weights move as
    ``w += a (o - w) - a c_T`` (``c_T = p.complexity_prior``, components falling below 0 are
    dropped); the owner's mean and variance move with rate ``a / w``; a sample no component
    owns replaces the lightest component (weight ``a``, variance ``p.init_sigma_mm ** 2``).
    Invalid pixels (depth 0) are skipped.

    Parameters
    ----------
    frames : iterable of Frame
        Empty-belt frames, all of one size. Only ``depth`` is used.
    p : BackgroundParams
        ``n_mixtures``, ``history``, ``match_sigma``, ``init_sigma_mm``, ``complexity_prior``
        and ``min_sigma_mm`` (floor on each component's sigma) are read.

    Returns
    -------
    GmmModel
        Components sorted heaviest first.

    Raises
    ------
    BackgroundError
        No frames; frames of different sizes (the message names the frame key and both
        shapes); no valid depth in any frame.
    """
    if not isinstance(p, BackgroundParams):
        raise TypeError(f"`p` must be BackgroundParams, got {type(p).__name__}")
    state: _State | None = None
    first_shape: tuple[int, int] | None = None
    for i, frame in enumerate(frames):
        if not isinstance(frame, Frame):
            raise TypeError(f"frame {i} is a {type(frame).__name__}, not a Frame")
        if first_shape is None:
            first_shape = frame.shape
            state = _State.empty(p.n_mixtures, first_shape, p)
        elif frame.shape != first_shape:
            raise BackgroundError(
                f"frame {i} {frame.key!r} (shape {frame.shape}) differs from the first "
                f"training frame (shape {first_shape})"
            )
        assert state is not None
        state.update(frame.depth, p)
    if state is None:
        raise BackgroundError("fit_gmm: no training frames")
    if not (state.n > 0).any():
        raise BackgroundError(f"fit_gmm: no valid depth in {state.n_frames} training frames")
    return state.to_model()


@dataclass
class _State:
    """Mutable training state: the mixture plus each pixel's sample count."""

    w: np.ndarray  # (K, H, W) float32
    mu: np.ndarray  # (K, H, W) float32, mm
    var: np.ndarray  # (K, H, W) float32, mm^2
    n: np.ndarray  # (H, W) float32, valid samples so far
    n_frames: int

    @classmethod
    def empty(cls, k: int, shape: tuple[int, int], p: BackgroundParams) -> _State:
        z = np.zeros((k, *shape), np.float32)
        var0 = np.full((k, *shape), p.init_sigma_mm**2, np.float32)
        return cls(z, z.copy(), var0, np.zeros(shape, np.float32), 0)

    def update(self, depth_m: np.ndarray, p: BackgroundParams) -> None:
        k = self.w.shape[0]
        valid = depth_m > 0
        x = (depth_m * np.float32(MM_PER_M)).astype(np.float32)
        self.n += valid
        # Learning rate; 0 at invalid pixels, which freezes their weights, means and variances.
        alpha = np.where(valid, 1.0 / np.maximum(np.minimum(self.n, p.history), 1.0), 0.0)
        alpha = alpha.astype(np.float32)
        var_min = np.float32(p.min_sigma_mm**2)
        var_init = np.float32(p.init_sigma_mm**2)
        var_max = np.float32(max(_VAR_MAX_FACTOR * var_init, var_min))

        d = x[None] - self.mu
        d2 = d * d
        alive = self.w > 0
        close = alive & (d2 < np.float32(p.match_sigma**2) * self.var)
        owner = np.argmax(np.where(close, self.w, -1.0), axis=0)
        owned = close.any(axis=0) & valid
        comp = np.arange(k)[:, None, None]
        o = (comp == owner[None]) & owned[None]

        w = self.w + alpha * (o - self.w) - alpha * np.float32(p.complexity_prior)
        w = np.where(alive & (w > 0), w, 0).astype(np.float32)
        rho = np.where(o, np.minimum(alpha / np.maximum(w, 1e-12), 1.0), 0).astype(np.float32)
        mu = self.mu + rho * d
        var = np.clip(self.var + rho * (d2 - self.var), var_min, var_max)

        # A sample no component owns starts a new component in the lightest slot.
        new = valid & ~owned
        slot = (comp == np.argmin(w, axis=0)[None]) & new[None]
        w = np.where(slot, alpha, w)
        mu = np.where(slot, x, mu)
        var = np.where(slot, var_init, var)
        total = w.sum(axis=0)
        self.w = np.where(total > 0, w / np.where(total > 0, total, 1), 0).astype(np.float32)
        self.mu = mu.astype(np.float32)
        self.var = var.astype(np.float32)
        self.n_frames += 1

    def to_model(self) -> GmmModel:
        order = np.argsort(-self.w, axis=0, kind="stable")
        w = np.take_along_axis(self.w, order, axis=0)
        mu = np.where(w > 0, np.take_along_axis(self.mu, order, axis=0), 0)
        var = np.take_along_axis(self.var, order, axis=0)
        return GmmModel(
            w.astype(np.float32), mu.astype(np.float32), var.astype(np.float32), self.n_frames
        )
