"""The configuration of a Monte Carlo campaign (methods × visibilities × trials)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from uav_soil.errors import ConfigError
from uav_soil.search.policy import DEFAULT_METHODS, MethodSpec

__all__ = ["ABUNDANCE_BINS", "PAPER_THETAS", "CampaignConfig"]

PAPER_THETAS = (0.7, 0.2)
"""The paper's visibilities: high (0.7) and low (0.2)."""

ABUNDANCE_BINS: tuple[tuple[str, float, float], ...] = (
    ("<15%", 0.0, 0.15),
    ("15-30%", 0.15, 0.30),
    (">=30%", 0.30, 1.01),
)
"""Soil abundance bins of the summary (label, low inclusive, high exclusive); < 15 % is the
paper's "sparse"."""

Backend = Literal["local", "ray"]


@dataclass(frozen=True, kw_only=True)
class CampaignConfig:
    """Everything that determines a campaign's results (workers and backend do not)."""

    trials: int = 5000
    """Number of maps; every method and visibility runs on each of them."""
    seed: int = 0
    """Root entropy of the ``numpy.random.SeedSequence``; trial i uses spawn key (i,)."""
    methods: tuple[str, ...] = DEFAULT_METHODS
    """Method names as :meth:`MethodSpec.parse` reads them."""
    thetas: tuple[float, ...] = PAPER_THETAS
    """The world's visibility factors."""
    belief_thetas: tuple[float, ...] = ()
    """The policies' beliefs about theta; every belief runs in every world theta (the
    mismatch grid). Empty: each world's theta is believed (belief = truth)."""
    generator: Literal["fast", "literal"] = "fast"
    """Soil map generator (``literal`` is the paper's full-resolution pipeline)."""
    visibility: Literal["calibrated", "paper"] = "calibrated"
    """Visibility constants: calibrated (docs/paper-notes.md) or the paper's variance 0.15."""
    on_sighting: Literal["descend", "ascend"] = "descend"
    """Height change on a sighting (Algorithm 1's literal reading is ``ascend``)."""
    f_means: Literal["dive", "explore"] = "dive"
    """The action of probability f with nothing in view (Eq. 4's literal reading: explore)."""
    max_steps: int = 300
    """Actions before truncation."""
    lissajous_ratio: Literal["3:4", "golden"] = "3:4"
    """Lissajous frequencies: 3:4 (default) or the irrational golden-ratio/2 of
    Steckenrider et al."""
    only_trials: tuple[int, ...] = field(default=())
    """Run only these trial indices (to re-run single trials); empty = 0..trials-1."""

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"--trials must be >= 1, got {self.trials}")
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")
        if not self.methods:
            raise ConfigError("at least one method is needed")
        for m in self.methods:
            MethodSpec.parse(m)
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"duplicate methods in {', '.join(self.methods)}")
        if not self.thetas:
            raise ConfigError("at least one theta is needed")
        for t in self.thetas:
            if not (math.isfinite(t) and t > 0):
                raise ConfigError(f"theta must be a number > 0, got {t}")
        if len(set(self.thetas)) != len(self.thetas):
            raise ConfigError(f"duplicate thetas in {self.thetas}")
        for t in self.belief_thetas:
            if not (math.isfinite(t) and t > 0):
                raise ConfigError(f"belief theta must be a number > 0, got {t}")
        if len(set(self.belief_thetas)) != len(self.belief_thetas):
            raise ConfigError(f"duplicate belief thetas in {self.belief_thetas}")
        if self.generator not in ("fast", "literal"):
            raise ConfigError(f"generator must be 'fast' or 'literal', got {self.generator!r}")
        if self.visibility not in ("calibrated", "paper"):
            raise ConfigError(f"visibility must be 'calibrated' or 'paper', "
                              f"got {self.visibility!r}")
        if self.on_sighting not in ("descend", "ascend"):
            raise ConfigError(f"on_sighting must be 'descend' or 'ascend', "
                              f"got {self.on_sighting!r}")
        if self.f_means not in ("dive", "explore"):
            raise ConfigError(f"f_means must be 'dive' or 'explore', got {self.f_means!r}")
        if self.max_steps < 1:
            raise ConfigError(f"--max-steps must be >= 1, got {self.max_steps}")
        if self.lissajous_ratio not in ("3:4", "golden"):
            raise ConfigError(f"lissajous_ratio must be '3:4' or 'golden', "
                              f"got {self.lissajous_ratio!r}")
        for i in self.only_trials:
            if not 0 <= i < self.trials:
                raise ConfigError(f"trial index {i} is outside 0..{self.trials - 1}")

    @property
    def method_names(self) -> tuple[str, ...]:
        """Canonical method names (``heuristic-lissajous`` becomes ``heuristic+lissajous``)."""
        return tuple(MethodSpec.parse(m).name for m in self.methods)

    @property
    def trial_indices(self) -> tuple[int, ...]:
        return tuple(sorted(set(self.only_trials))) if self.only_trials else tuple(
            range(self.trials))

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["methods"] = list(self.method_names)
        d["thetas"] = list(self.thetas)
        d["belief_thetas"] = list(self.belief_thetas)
        d["only_trials"] = list(self.only_trials)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> CampaignConfig:
        kw = dict(d)
        kw["methods"] = tuple(kw["methods"])
        kw["thetas"] = tuple(float(t) for t in kw["thetas"])
        kw["belief_thetas"] = tuple(float(t) for t in kw.get("belief_thetas", ()))
        kw["only_trials"] = tuple(kw.get("only_trials", ()))
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in kw.items() if k in known})
