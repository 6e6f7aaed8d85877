"""numba, optional, for the compiled loops: the decorators, and a safe cache for a compiled
function that calls compiled code in other modules.

numba checks a cached function against the hash of its own source file only. A caller whose
compiled code includes callees from other files (numba links and inlines them into it) would
go on running their old code after an edit there. :func:`stamp_with_callees` adds those
files' hashes to the stamp numba checks, so an edit in any of them makes the cache stale.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

__all__ = ["AVAILABLE", "njit", "njit_inline", "stamp_with_callees"]

try:  # numba is optional: the plain path gives the same results, only slower.
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised when numba is not installed
    numba = None  # type: ignore[assignment]
    AVAILABLE = False


def njit(f: Any) -> Any:
    """Compiled and cached on disk (without numba: ``f`` itself)."""
    return numba.njit(cache=True, nogil=True)(f) if AVAILABLE else f


def njit_inline(f: Any) -> Any:
    """For a helper of the per-step loops: inlined where it is called (numba's IR), not a
    call per step; never compiled alone, so never cached."""
    return numba.njit(cache=True, nogil=True, inline="always")(f) if AVAILABLE else f


def stamp_with_callees(namespace: dict[str, Any], *modules: Any) -> bool:
    """Add the hashes of ``modules``' files to the cache stamp of every compiled function
    defined in ``namespace`` (a module's ``globals()``; imported ones are left alone).
    False when numba is missing or its internals differ from those this expects (a test
    then fails: see tests/campaign/test_compile.py)."""
    if not AVAILABLE:
        return False
    from numba.core.registry import CPUDispatcher

    try:
        digests = tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest()
                        for m in modules)
    except (OSError, TypeError):  # sources not plain files (a zip import): numba's own stamp
        return False
    name = namespace["__name__"]
    stamped = False
    for v in list(namespace.values()):
        if not (isinstance(v, CPUDispatcher) and v.py_func.__module__ == name):
            continue
        try:
            cache_file = v._cache._cache_file  # type: ignore[attr-defined]
            own = cache_file._source_stamp
        except AttributeError:
            return False
        cache_file._source_stamp = (own, *digests)
        stamped = True
    return stamped
