"""The sampler's time at a found point: ``[on_found]`` besides its ``action``.

The dwell on the ground, the hook command that says a sample is taken, the MQTT confirmation
and what a sample not confirmed does; flown by :mod:`uav_soil.flight._sampler`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from uav_soil.mission._reader import _Reader

__all__ = ["SamplerSpec", "parse_sampler"]


@dataclass(frozen=True, kw_only=True)
class SamplerSpec:
    """The sampler's time at a found point (``[on_found]`` besides ``action``)."""

    dwell_s: float = 0.0
    """Vehicle-clock seconds on the ground after landing to sample (``hover``: over the
    point, instead of the 3 s default)."""
    command: str = ""
    """A shell command run at each sample: the sample's record as JSON on stdin, exit 0 when
    the sample is taken. Empty: none."""
    command_timeout_s: float = 120.0
    """Wall seconds the command may take; then it is killed and counts as not done."""
    confirm: Literal["none", "mqtt"] = "none"
    """``mqtt``: wait for the MQTT command ``sample_done`` before taking off again."""
    confirm_timeout_s: float = 300.0
    """Wall seconds to wait for that confirmation."""
    on_timeout: Literal["continue", "rtl"] = "continue"
    """A sample not confirmed (command failed or timed out, no confirmation): record the cell
    ``not_confirmed`` and go on (``continue``; a resume flies it again), or end the job and
    return (``rtl``)."""


def parse_sampler(r: _Reader, o: dict[str, Any]) -> SamplerSpec:
    """The ``[on_found]`` table's sampler keys (the keys themselves are checked by the
    caller)."""
    return SamplerSpec(
        dwell_s=r.num("on_found", o, "dwell_s", 0.0, lo=0.0, hi=3600.0),
        command=r.str_("on_found", o, "command", ""),
        command_timeout_s=r.num("on_found", o, "command_timeout_s", 120.0, lo=0.1, hi=3600.0),
        confirm=r.str_("on_found", o, "confirm", "none", ("none", "mqtt")),  # type: ignore[arg-type]
        confirm_timeout_s=r.num("on_found", o, "confirm_timeout_s", 300.0, lo=0.1, hi=86400.0),
        on_timeout=r.str_("on_found", o, "on_timeout", "continue",  # type: ignore[arg-type]
                          ("continue", "rtl")))
