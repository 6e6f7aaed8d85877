"""The compiled episode loop's one-time cost: numba compiles it on first use (seconds; longer
on a loaded machine) and keeps the machine code in its cache (``cache=True``: ``__pycache__``
beside the installed sources; numba's user-wide cache when that folder is not writable;
``NUMBA_CACHE_DIR`` when set). Later runs load it in well under a second.

``uav-soil experiment --warm`` (``make warm``) does it ahead; a cold run says so before it
starts instead of sitting silent.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

__all__ = ["cache_is_warm", "warm_up"]

_MAX_WARM_TRIALS = 20


def _cache_state() -> tuple[int, int] | None:
    """(compiled functions with a current cache entry, compiled functions), or None when
    numba is missing or its cache cannot be inspected."""
    from uav_soil.search import _fast, _fast_blob, _fast_draws, _fast_seek, _fast_view, bound, seek
    from uav_soil.world import _upsample

    if not _fast.AVAILABLE:
        return None
    try:
        from numba.core.registry import CPUDispatcher

        # not the helpers numba inlines into their callers: they are never compiled alone
        modules = (_fast, _fast_blob, _fast_draws, _fast_view, _fast_seek, bound, seek)
        found = {id(v): v for module in modules
                 for v in vars(module).values() if isinstance(v, CPUDispatcher)
                 and v.targetoptions.get("inline") != "always"}
        dispatchers: list[Any] = [*found.values(), *_upsample.compiled_passes()]
        # numba's index loader returns {} for a missing or stale (source changed) index.
        warm = sum(1 for d in dispatchers if d._cache._cache_file._load_index())
        return warm, len(dispatchers)
    except Exception:  # a private numba API: unknown rather than wrong
        return None


def cache_is_warm() -> bool | None:
    """Whether every compiled function of the episode loop has a current cache entry for this
    machine (None when numba is missing or its cache cannot be inspected)."""
    state = _cache_state()
    return None if state is None else state[1] > 0 and state[0] == state[1]


def warm_up(stream: TextIO | None = None) -> bool:
    """Compile (or load) the episode loop by running one tiny trial; with ``stream``, say so
    first when the cache is cold. Returns whether it had to compile."""
    cold = cache_is_warm() is False
    if cold and stream is not None:
        print("uav-soil: compiling the campaign's episode loop once (numba, once: several "
              "seconds; cached for later runs)...", file=stream, flush=True)
    from uav_soil.campaign.config import CampaignConfig
    from uav_soil.campaign.runner import run_trial
    from uav_soil.search.policy import DEFAULT_METHODS

    # Full trials of every default method until every compiled function has run (and so is
    # compiled and cached; some branches need a particular map): a few trials, ~10 ms each.
    # A trial that caches nothing more ends it too: a function only ever called from another
    # compiled one keeps a stale entry when its caller loads from the cache (an edited
    # working tree), and more trials would not change that.
    cfg = CampaignConfig(trials=_MAX_WARM_TRIALS, seed=0, methods=tuple(DEFAULT_METHODS))
    before = _cache_state()
    for trial in range(_MAX_WARM_TRIALS):
        run_trial(cfg, trial)
        now = _cache_state()
        if now is None or now[0] == now[1] or (trial > 0 and now == before):
            break
        before = now
    return cold


if __name__ == "__main__":  # pragma: no cover - `python -m uav_soil.campaign._compile`
    warm_up(sys.stderr)
