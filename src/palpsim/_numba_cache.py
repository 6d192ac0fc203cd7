"""Numba's on-disk cache, made to notice changes in the compiled functions a module calls
from other modules.

numba (0.68) keys a cached function on a hash of its own source file only. A cached
``@njit`` function that calls ``@njit`` functions of another module links their machine code
into its own cached object, so after an edit of the callee's module the caller would load
the old callee from its cache (numba's documented limitation: "changes in other files ...
are not detected"). :func:`depend_on` adds the callees' files to the source stamp of every
cached function of the calling module: an edit of any of them recompiles the caller.

It works through numba's cache-locator list (``numba.core.caching.CacheImpl``): one locator
class, put first, that answers only for the registered modules, takes the locator numba
would have chosen and extends its stamp. Where numba's internals differ (another version),
nothing is registered and the caching is numba's own.
"""

from __future__ import annotations

import hashlib
import os

__all__ = ["depend_on"]

_DEPS: dict[str, tuple[str, ...]] = {}  # absolute source file -> the files its cached functions call into


def _stamp(paths: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as f:
            h.update(f.read())
    return h.hexdigest()


def _install() -> bool:
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    base = getattr(caching, "_CacheLocator", None)
    if not isinstance(classes, list) or base is None:  # pragma: no cover - another numba
        return False
    if any(getattr(c, "_palpsim_deps", False) for c in classes):
        return True

    class _DependencyLocator(base):
        _palpsim_deps = True

        @classmethod
        def from_function(cls, py_func, py_file):
            deps = _DEPS.get(os.path.abspath(py_file))
            if deps is None:
                return None
            for other in classes:
                if other is cls:
                    continue
                loc = other.from_function(py_func, py_file)
                if loc is not None:
                    own = loc.get_source_stamp
                    extra = _stamp(deps)
                    loc.get_source_stamp = lambda: (own(), extra)  # the callees' sources too
                    return loc
            return None

        def get_cache_path(self):  # pragma: no cover - from_function returns numba's locators
            raise NotImplementedError

        def get_source_stamp(self):  # pragma: no cover
            raise NotImplementedError

        def get_disambiguator(self):  # pragma: no cover
            raise NotImplementedError

    classes.insert(0, _DependencyLocator)
    return True


def depend_on(module_file: str, *callee_files: str) -> bool:
    """Make the cached functions of ``module_file`` recompile when any of ``callee_files``
    changes (call it at the top of the module, before its ``@njit(cache=True)``
    definitions compile). Returns whether numba's cache took the hook."""
    _DEPS[os.path.abspath(module_file)] = tuple(os.path.abspath(f) for f in callee_files)
    return _install()
