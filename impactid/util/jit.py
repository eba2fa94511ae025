"""Compiled kernels with an on-disk cache that lives outside the installed package.

numba's ``cache=True`` writes ``*.nbi``/``*.nbc`` files into the package's own ``__pycache__``.
After ``pip uninstall`` those files stay behind, and the leftover folder then shadows a later
editable install as a namespace package (``No module named impactid.model.planar3``: the README's
Quick start broke exactly this way).  :func:`jit` compiles like ``numba.njit`` but keeps its cache in
the user's cache folder:

* ``$IMPACTID_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/impactid/numba``, else
  ``~/.cache/impactid/numba``;
* one sub-folder per source folder (hashed path), and numba's own source stamps, so an installed copy
  and an editable checkout never read each other's entries;
* if that folder cannot be written, the kernels are compiled in memory, uncached.

Nothing global is changed: numba's configuration stays as the user set it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

from numba import njit
from numba.core import caching


def cache_root() -> Path:
    """Folder of impactid's compiled-kernel cache (see the module docstring)."""
    explicit = os.environ.get("IMPACTID_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "impactid" / "numba"


SHARED_KERNELS = (Path(__file__).resolve().parent.parent / "model" / "kernels.py",)
"""Source files whose compiled functions other modules' kernels call (the streaming steps call the model's terms):
numba stamps a cache entry with its own file only, so an entry would outlive an edit of a kernel it calls; every
entry's stamp here includes these files' too."""


class _UserCacheLocator(caching.UserProvidedCacheLocator):
    """numba's user-provided locator, pointed at :func:`cache_root` instead of ``NUMBA_CACHE_DIR``, its stamp
    including :data:`SHARED_KERNELS`."""

    def get_source_stamp(self) -> Any:
        stamp = super().get_source_stamp()
        for path in SHARED_KERNELS:
            try:
                st = os.stat(path)
            except OSError:
                continue
            stamp = (*stamp, st.st_mtime, st.st_size)
        return stamp

    def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(cache_root() / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> "_UserCacheLocator | None":
        if not os.path.exists(py_file):
            return None
        locator = cls(py_func, py_file)
        try:
            locator.ensure_cache_path()
        except OSError:
            return None  # not writable: compile uncached
        return locator


class _CacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_UserCacheLocator]


class _FunctionCache(caching.FunctionCache):
    _impl_class = _CacheImpl


def jit(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit(fn, **options)`` with its cache in :func:`cache_root` (never inside the package).

    ``@jit`` or ``@jit(inline="always")`` (numba's options: an inlined callee's array views then cost nothing,
    where a call that passes them costs tens of nanoseconds each)."""
    if fn is None:
        return lambda f: jit(f, **options)
    dispatcher = njit(fn, **options)
    try:
        dispatcher._cache = _FunctionCache(dispatcher.py_func)  # what Dispatcher.enable_caching() does
    except RuntimeError:  # numba found no usable locator: stay uncached
        pass
    return dispatcher


STEP_SIGNATURES = ("int64(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1])",)
"""The signature of a streaming step ``step(state, q, qd, tau, out) -> status``: contiguous float64 vectors (a
strided one is copied by the caller).  A second, strided signature added to the steps' compile time on a cold
cache (measured: momentum's 6.8 s without it, 9.2 s with; the Kalman filter's 13.6 and 29.5 s), for a case a
control loop rarely has."""


def seal(dispatcher: Any, signatures: tuple[str, ...] = STEP_SIGNATURES) -> Any:
    """Compile ``dispatcher`` for ``signatures`` (from the cache when it holds them) and allow no other: a call
    with other argument types (a list, another dtype, a matrix) then raises TypeError at once instead of
    compiling at the control rate, and the caller converts.  Idempotent; returns the dispatcher."""
    if not getattr(dispatcher, "_impactid_sealed", False):
        for signature in signatures:
            dispatcher.compile(signature)
        dispatcher.disable_compile()
        dispatcher._impactid_sealed = True
    return dispatcher
