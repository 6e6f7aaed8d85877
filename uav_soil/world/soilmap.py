"""Soil maps: the paper's OpenCV generator, a fast equivalent, and PNG masks.

A map is a binary mask indexed ``mask[row, col]``; positions on it are ``(x_px, y_px) =
(col, row)`` with x to the right (east) and y down (south). Soil is 255, everything else 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from uav_soil.errors import ConfigError, MapError

__all__ = ["MapConfig", "SoilMap", "generate_map", "load_map_png"]

Generator = Literal["fast", "literal"]


@dataclass(frozen=True, kw_only=True)
class MapConfig:
    """How soil maps are generated (the paper's pipeline, docs/paper-notes.md)."""

    size_px: int = 1000
    """Side of the square map in pixels."""
    sigma_px: float = 25.0
    """Gaussian blur sigma of the white noise, pixels."""
    close_px: int = 15
    """Diameter of the elliptical structuring element of the closing, pixels."""
    abundance_min: float = 0.05
    """Lower bound of the uniform target abundance."""
    abundance_max: float = 0.50
    """Upper bound of the uniform target abundance."""
    generator: Generator = "fast"
    """``literal``: full-resolution float blur as the paper; ``fast``: the same field drawn,
    thresholded and closed at a fifth of the resolution, then upsampled (same abundance and
    blob statistics, tests/campaign/test_maps.py; ~1 ms instead of ~80 ms a map)."""
    max_draws: int = 200
    """Redraws allowed for the no-spawn-in-soil rule before giving up."""

    def __post_init__(self) -> None:
        if self.size_px < 32:
            raise ConfigError(f"size_px must be >= 32, got {self.size_px}")
        if not self.sigma_px > 0:
            raise ConfigError(f"sigma_px must be > 0, got {self.sigma_px}")
        if self.close_px < 0:
            raise ConfigError(f"close_px must be >= 0, got {self.close_px}")
        if not 0.0 < self.abundance_min <= self.abundance_max < 1.0:
            raise ConfigError(
                "abundance bounds must satisfy 0 < min <= max < 1, got "
                f"{self.abundance_min}, {self.abundance_max}"
            )
        if self.generator not in ("fast", "literal"):
            raise ConfigError(f"generator must be 'fast' or 'literal', got {self.generator!r}")
        if self.max_draws < 1:
            raise ConfigError(f"max_draws must be >= 1, got {self.max_draws}")


@dataclass(frozen=True, eq=False)
class SoilMap:
    """A binary soil mask with its ground resolution."""

    mask: np.ndarray
    """uint8 array (rows, cols), 255 = soil, 0 = not soil. Treat it as read-only."""
    resolution_m_px: float = 1.0
    """Ground size of one pixel in metres (1.0 for the paper's unitless maps)."""
    target_abundance: float = float("nan")
    """Abundance the generator aimed for (NaN for a loaded mask)."""
    draws: int = 1
    """How many maps were drawn to satisfy the no-spawn-in-soil rule."""
    abundance: float = field(init=False)
    """Soil fraction actually in the mask (after closing)."""

    def __post_init__(self) -> None:
        if self.mask.ndim != 2 or self.mask.dtype != np.uint8:
            raise MapError(f"a soil mask must be a 2-D uint8 array, got {self.mask.dtype} "
                           f"with shape {self.mask.shape}")
        if not (math.isfinite(self.resolution_m_px) and self.resolution_m_px > 0):
            raise MapError(f"resolution must be a positive number of m/px, "
                           f"got {self.resolution_m_px}")
        self.mask.flags.writeable = False
        object.__setattr__(self, "abundance", float(np.count_nonzero(self.mask)) / self.mask.size)

    @property
    def height_px(self) -> int:
        return int(self.mask.shape[0])

    @property
    def width_px(self) -> int:
        return int(self.mask.shape[1])

    @property
    def center_px(self) -> tuple[float, float]:
        """The start position of the paper: the centre pixel (500, 500) of a 1000² map."""
        return (float(self.width_px // 2), float(self.height_px // 2))

    def contains(self, x_px: float, y_px: float) -> bool:
        """Whether a position lies on the map."""
        return 0.0 <= x_px <= self.width_px - 1 and 0.0 <= y_px <= self.height_px - 1

    def is_soil(self, x_px: float, y_px: float) -> bool:
        """Whether the pixel under a position is soil (outside the map is not soil)."""
        col, row = int(round(x_px)), int(round(y_px))
        if 0 <= row < self.height_px and 0 <= col < self.width_px:
            return bool(self.mask[row, col])
        return False


_FAST_FACTOR = 5


def _field_literal(rng_noise: np.ndarray, cfg: MapConfig) -> np.ndarray:
    # float32 before the blur: a uint8 blur at sigma 25 leaves ~8 grey levels (docs/paper-notes.md).
    blurred = cv2.GaussianBlur(rng_noise.astype(np.float32), (0, 0), cfg.sigma_px)
    return cv2.normalize(blurred, None, 0.0, 255.0, cv2.NORM_MINMAX)


def _threshold_close(values: np.ndarray, abundance: float, cfg: MapConfig,
                     quantile_sample: np.ndarray) -> np.ndarray:
    level = float(np.quantile(quantile_sample, 1.0 - abundance))
    mask = np.where(values > level, np.uint8(255), np.uint8(0))
    if cfg.close_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px))
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    return mask


def _draw_literal(rng: np.random.Generator, abundance: float, cfg: MapConfig) -> np.ndarray:
    noise = rng.integers(0, 256, size=(cfg.size_px, cfg.size_px), dtype=np.uint8)
    values = _field_literal(noise, cfg)
    return _threshold_close(values, abundance, cfg, values)


class _FastGenerator:
    """The paper's pipeline at a fifth of the resolution, upsampled at the end.

    A sigma-25 blur leaves nothing above ~1/25 px^-1, so the field is drawn on a 5x coarser
    grid (sigma 5 there). Thresholding commutes with a flat grey closing, so closing the coarse
    field with the closing element scaled by 1/5 (15 px -> 3) and thresholding the upsampled
    result is the closing done at the coarse scale; the 15 px closing barely changes these
    maps anyway. The threshold is the quantile of the coarse field (the same distribution).
    The bicubic upsample and the threshold are one compiled pass (``_upsample``: OpenCV's
    own bicubic arithmetic, not the IPP routine its wheels call); the centre pixel is
    evaluated alone first, so a draw with soil under the start costs no upsample.
    """

    def __init__(self, cfg: MapConfig) -> None:
        # imported here: the module compiles with numba, which flying does not need
        from uav_soil.world._upsample import CubicThreshold, quantile32

        self.quantile = quantile32
        f = _FAST_FACTOR
        self.cfg = cfg
        self.low_px = -(-cfg.size_px // f)
        sigma = cfg.sigma_px / f
        ksize = 2 * int(math.ceil(4.0 * sigma)) + 1  # what GaussianBlur picks for float32
        self.kernel = cv2.getGaussianKernel(ksize, sigma, cv2.CV_32F)
        k = int(round(cfg.close_px / f))
        self.close = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k | 1, k | 1))
                      if k >= 2 else None)
        self.upsample = CubicThreshold(src_px=self.low_px, factor=f, size_px=cfg.size_px)

    def draw(self, rng: np.random.Generator, abundance: float) -> np.ndarray | None:
        """A mask, or None when the centre would be soil (the caller redraws)."""
        noise = rng.random((self.low_px, self.low_px), dtype=np.float32)
        low = cv2.sepFilter2D(noise, -1, self.kernel, self.kernel)
        level = self.quantile(low, 1.0 - abundance)
        if self.close is not None:
            low = cv2.morphologyEx(low, cv2.MORPH_CLOSE, self.close)
        c = self.cfg.size_px // 2
        if self.upsample.value(low, c, c) > np.float32(level):
            return None
        mask = self.upsample.mask(low, level)
        return None if mask[c, c] else mask


@functools.lru_cache(maxsize=8)
def _fast_generator(cfg: MapConfig) -> _FastGenerator:
    return _FastGenerator(cfg)


def generate_map(rng: np.random.Generator, *, config: MapConfig | None = None,
                 abundance: float | None = None) -> SoilMap:
    """Draw a soil map whose centre pixel is not soil.

    ``abundance`` is the target soil fraction; by default it is drawn from
    U(abundance_min, abundance_max). A map with soil under the centre is redrawn with the same
    target (the robot must not spawn in soil).
    """
    cfg = config or MapConfig()
    if abundance is None:
        abundance = float(rng.uniform(cfg.abundance_min, cfg.abundance_max))
    if not 0.0 < abundance < 1.0:
        raise ConfigError(f"abundance must be in (0, 1), got {abundance}")
    c = cfg.size_px // 2
    fast = _fast_generator(cfg) if cfg.generator == "fast" else None
    for draw in range(1, cfg.max_draws + 1):
        if fast is not None:
            mask = fast.draw(rng, abundance)
            if mask is None:
                continue
        else:
            mask = _draw_literal(rng, abundance, cfg)
            if mask[c, c]:
                continue
        return SoilMap(mask, 1.0, abundance, draw)
    raise MapError(f"no map without soil at the centre in {cfg.max_draws} draws "
                   f"(abundance {abundance:.3f})")


_GREY_LO, _GREY_HI = 32, 223
"""A mask pixel is black (not soil) at <= 32 and white (soil) at >= 223; between is grey."""
_MAX_GREY_FRACTION = 0.01
"""A mask may have this share of grey pixels (anti-aliased or JPEG edges), no more."""


def load_map_png(path: str | Path, resolution_m_px: float = 1.0) -> SoilMap:
    """Load a binary soil mask from an image: white (>= 128 after the check) is soil.

    The image must be a mask, not a photo: a colour image (channels that differ by more than
    32 on more than 1 % of its pixels) or a grey one with more than 1 % of its pixels
    between 32 and 223 is refused with a :class:`MapError` saying so, instead of being read
    as some arbitrary soil share (a photo of a field reads as abundance 0). A 0/1 mask is
    read as 0/255; an alpha channel is ignored; 16-bit images are scaled to 8 bits.
    """
    p = Path(path)
    if not (math.isfinite(resolution_m_px) and resolution_m_px > 0):
        raise ConfigError(f"resolution must be a positive number of m/px, got {resolution_m_px}")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read map {p}: {exc.strerror or exc}") from exc
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise MapError(f"{p} is not a readable image")
    if img.dtype == np.uint16:
        img = (np.asarray(img, np.uint32) // 257).astype(np.uint8)
    if img.dtype != np.uint8:
        raise MapError(f"{p}: a soil mask must be an 8- or 16-bit image, got {img.dtype}")
    if img.ndim == 3:
        colour = img[..., :3] if img.shape[2] >= 3 else img[..., :1]
        spread = colour.max(axis=2).astype(np.int16) - colour.min(axis=2)
        coloured = float(np.count_nonzero(spread > _GREY_LO)) / spread.size
        if coloured > _MAX_GREY_FRACTION:
            raise MapError(f"{p} is a colour image ({100 * coloured:.0f} % of its pixels "
                           "coloured), not a soil mask: save soil as white (255) and the rest "
                           "as black (0)")
        img = colour[..., 0]
    if min(img.shape) < 25:
        raise MapError(f"{p} is {img.shape[1]}x{img.shape[0]} px; a map needs at least 25x25")
    if int(img.max()) == 1:  # a 0/1 mask (a boolean array saved as it is)
        img = img * np.uint8(255)
    grey = float(np.count_nonzero((img > _GREY_LO) & (img < _GREY_HI))) / img.size
    if grey > _MAX_GREY_FRACTION:
        raise MapError(f"{p} is not a binary soil mask: {100 * grey:.0f} % of its pixels are "
                       f"grey (between {_GREY_LO} and {_GREY_HI}); save soil as white (255) "
                       "and the rest as black (0)")
    mask = np.where(img >= 128, np.uint8(255), np.uint8(0))
    return SoilMap(mask, float(resolution_m_px))
