"""numba, optional, for the compiled loops: the decorators, and a safe cache for a compiled
function that calls compiled code in other modules.

numba checks a cached function against the hash of its own source file only. A caller whose
compiled code includes callees from other files (numba links and inlines them into it) would
go on running their old code after an edit there. :func:`stamp_with_callees` adds those
files' hashes to the stamp numba checks, so an edit in any of them makes the cache stale.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["AVAILABLE", "jitable", "njit", "njit_inline", "stamp_with_callees"]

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


def jitable(f: Any) -> Any:
    """A plain Python function that compiled code may call too (numba's register_jitable):
    the interpreter runs ``f`` itself, a compiled caller compiles it into its own code
    (so that caller's cache must be stamped with ``f``'s file: :func:`stamp_with_callees`)."""
    f.__jitable__ = True  # for compiled_callees
    if not AVAILABLE:
        return f
    from numba.extending import register_jitable

    return register_jitable(f)


def _compiled_in(module: ModuleType) -> bool:
    """Whether ``module`` defines code that compiled callers compile into theirs."""
    from numba.core.registry import CPUDispatcher

    name = module.__name__
    return any((isinstance(v, CPUDispatcher) and v.py_func.__module__ == name)
               or (getattr(v, "__jitable__", False) and getattr(v, "__module__", None) == name)
               for v in vars(module).values())


def compiled_callees(namespace: dict[str, Any]) -> list[ModuleType]:
    """The project's modules with compiled code that ``namespace`` (a module's ``globals()``)
    reaches through its imports (modules, functions), transitively through such modules."""
    own = namespace["__name__"]
    root = own.split(".")[0]
    found: dict[str, ModuleType] = {}
    todo = [namespace]
    while todo:
        for v in list(todo.pop().values()):
            if isinstance(v, ModuleType):
                m: ModuleType | None = v
            else:
                func = getattr(v, "py_func", v)
                m = sys.modules.get(getattr(func, "__module__", None) or "")
            if (m is None or m.__name__ in found or m.__name__ == own
                    or not m.__name__.startswith(root + ".") or not _compiled_in(m)):
                continue
            found[m.__name__] = m
            todo.append(vars(m))
    return sorted(found.values(), key=lambda m: m.__name__)


def stamp_with_callees(namespace: dict[str, Any]) -> bool:
    """Add the hashes of the files of :func:`compiled_callees` (``namespace``'s) to the
    cache stamp of every compiled function defined in ``namespace`` (a module's
    ``globals()``; imported ones are left alone). Call it at the end of the module, once
    its imports are done. False when numba is missing or its internals differ from those
    this expects (a test then fails: see tests/campaign/test_compile.py)."""
    if not AVAILABLE:
        return False
    from numba.core.registry import CPUDispatcher

    modules = compiled_callees(namespace)
    try:
        digests = tuple(hashlib.sha256(Path(m.__file__ or "").read_bytes()).digest()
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
