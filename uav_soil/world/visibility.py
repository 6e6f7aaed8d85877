"""The visibility model (Eq. 8, Fig. 5): soil fades into noise as the camera climbs.

``alpha = sigmoid(zh / theta) + nu`` (clipped to [0, 1]) is the weight of a noise image that is
mostly 0; ``blended = (1 - alpha) * view + alpha * noise`` is thresholded at ``t``. The literal
constants hide all soil (docs/paper-notes.md, "Visibility"), so the calibrated ones are the
default and the paper's ``variance 0.15`` is the ``paper`` preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.world.camera import level_to_zh

__all__ = ["VisibilityModel", "sigmoid"]

_GREYS = np.arange(256, dtype=np.float64)


def sigmoid(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


@dataclass(frozen=True, kw_only=True)
class VisibilityModel:
    """How a true view becomes the binary image the agent sees."""

    theta: float = 0.7
    """Visibility factor: 0.7 high, 0.2 low. Must be > 0."""
    threshold: int = 40
    """Binary threshold t on the blended grey image (feasible about 35-45)."""
    noise_fraction: float = 0.015
    """Share of noise pixels at 255 (the rest are 0), redrawn every observation."""
    nu_sd: float = 0.02
    """Standard deviation of the scalar nu added to alpha; the paper's variance 0.15 is 0.387."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.theta) and self.theta > 0):
            raise ConfigError(f"theta must be a number > 0, got {self.theta}")
        if not 0 < self.threshold <= 255:
            raise ConfigError(f"threshold must be in (0, 255], got {self.threshold}")
        if not 0.0 <= self.noise_fraction <= 1.0:
            raise ConfigError(f"noise_fraction must be in [0, 1], got {self.noise_fraction}")
        if not (math.isfinite(self.nu_sd) and self.nu_sd >= 0):
            raise ConfigError(f"nu_sd must be >= 0, got {self.nu_sd}")

    @classmethod
    def preset(cls, name: Literal["calibrated", "paper"], theta: float) -> VisibilityModel:
        """``calibrated`` (default, reproduces the Fig. 5 caption) or ``paper`` (sd 0.387)."""
        if name == "calibrated":
            return cls(theta=theta)
        if name == "paper":
            return cls(theta=theta, nu_sd=math.sqrt(0.15))
        raise ConfigError(f"unknown visibility preset {name!r}; use 'calibrated' or 'paper'")

    def base_alpha(self, level: int) -> float:
        """sigmoid(zh / theta), the noise weight before nu."""
        return sigmoid(level_to_zh(level) / self.theta)

    def observe(self, view: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
        """The binary image (bool) the agent sees for a true grey view (uint8, 0..255)."""
        alpha = self.base_alpha(level) + float(rng.normal(0.0, self.nu_sd))
        alpha = min(1.0, max(0.0, alpha))
        noise_on = rng.random(view.shape) < self.noise_fraction
        if view.dtype != np.uint8:
            return self._observe_literal(view, alpha, noise_on)
        # The view has 256 grey levels: evaluate the blend once per level (same float ops as
        # the literal formula, so bit-identical) and look the pixels up.
        base = _GREYS * (1.0 - alpha)
        lut = np.concatenate((np.rint(base) >= self.threshold,
                              np.rint(base + 255.0 * alpha) >= self.threshold))
        index = view.astype(np.intp)
        index[noise_on] += 256
        return lut[index]

    def _observe_literal(self, view: np.ndarray, alpha: float, noise_on: np.ndarray
                         ) -> np.ndarray:
        # addWeighted(view, 1-a, noise, a, 0) rounds half to even, as np.rint does.
        blended = np.rint(view * (1.0 - alpha) + np.where(noise_on, 255.0 * alpha, 0.0))
        return np.asarray(blended >= self.threshold)

    def error_rates(self, level: int, rng: np.random.Generator, *, trials: int = 2000
                    ) -> tuple[float, float]:
        """(false-negative, false-positive) pixel rates at a level, by simulation (Fig. 5):
        ``trials`` observations each of an all-soil and an all-ground 25 x 25 view, with the
        blend and threshold of :meth:`observe` (drawn in one batch, not view by view)."""
        side = 25
        alpha = np.clip(self.base_alpha(level) + rng.normal(0.0, self.nu_sd, size=(trials, 2)),
                        0.0, 1.0)
        noise_on = rng.random((trials, 2, side * side)) < self.noise_fraction
        base = np.array([255.0, 0.0]) * (1.0 - alpha)  # a soil view's grey, a ground view's
        seen_clean = np.rint(base) >= self.threshold
        seen_noisy = np.rint(base + 255.0 * alpha) >= self.threshold
        seen = np.where(noise_on, seen_noisy[..., None], seen_clean[..., None])
        share = seen.mean(axis=2)
        return float(np.mean(1.0 - share[:, 0])), float(np.mean(share[:, 1]))
