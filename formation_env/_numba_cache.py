"""Keep numba's on-disk cache honest, wherever it lives, and never let it break a run.

Why: numba's ``cache=True`` checks an entry against the content of the file that defines
the function only. A kernel that compiles in functions or constants from another module
(the fused step inlines the curve table, the Newton update, ``mod_2pi`` and the IP block)
would keep serving old machine code after an edit there, whether the cache sits in
``__pycache__``, in ``NUMBA_CACHE_DIR`` or in the user-wide fallback directory.

:func:`install` (run when this module is first imported, which the ``core`` and
``shapes`` packages, home of every kernel, do before anything else) puts
a cache locator in front of numba's own for the functions of this package. It delegates
the choice of directory to numba's locators and changes three things:

* the freshness stamp is a hash of the defining module *and of every module of the
  package that it imports, transitively* (what a kernel can inline), so any edit there
  invalidates the entry, in every cache directory;
* where no cache directory is writable (a read-only install with a read-only HOME),
  kernels compile without caching, after one warning, instead of numba's
  ``RuntimeError: cannot cache function``;
* a corrupted entry (a truncated data file, a garbage index) is deleted and the kernel
  recompiled, with one warning, instead of an unpickling error on every run.
"""

from __future__ import annotations

import functools
import glob
import hashlib
import logging
import os
import re
import warnings
from typing import Any

from numba.core import caching

__all__ = [
    "CACHE_FALLBACK_WARNING",
    "COLD_START_SECONDS",
    "announce_if_cold",
    "dependency_hash",
    "install",
    "is_cached",
]

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
_PACKAGE = os.path.basename(_PACKAGE_DIR)
_IMPORT_RE = re.compile(
    rf"^[ \t]*(?:from[ \t]+({_PACKAGE}(?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)"
    rf"|import[ \t]+({_PACKAGE}(?:\.\w+)*))",
    re.MULTILINE,
)
#: the text of the warning given once when no cache directory is writable
CACHE_FALLBACK_WARNING = (
    "formation_env: no writable numba cache directory (package directory, NUMBA_CACHE_DIR "
    "and the user cache are read-only); kernels are compiled in every process, uncached"
)
_warned: set[str] = set()
#: the cold start announced to users: import to first step with an empty cache on a
#: 2-core machine (``python -m benchmarks.bench_coldstart``; docs/performance.md)
COLD_START_SECONDS = 30
_announced = False
#: numba's locator registry (named ``_CacheImpl`` before numba 0.62)
_IMPL: Any = getattr(caching, "CacheImpl", None) or caching._CacheImpl


def _warn_once(key: str, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def _module_file(dotted: str) -> str | None:
    """The source file of a dotted module name of this package, or None."""
    parts = dotted.split(".")[1:]
    base = os.path.join(_PACKAGE_DIR, *parts)
    for candidate in (base + ".py", os.path.join(base, "__init__.py")):
        if os.path.isfile(candidate):
            return candidate
    return None


def _imports(path: str) -> list[str]:
    """Files of this package that the module at ``path`` imports (names included:
    ``from formation_env import metrics`` imports ``metrics.py``)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError:
        return []
    found: list[str] = []
    for m in _IMPORT_RE.finditer(text):
        dotted = m.group(1) or m.group(3)
        names = re.findall(r"\w+", re.sub(r"#[^\n]*", "", m.group(2))) if m.group(2) else []
        subs = [_module_file(f"{dotted}.{name}") for name in names]
        found.extend(sub for sub in subs if sub)
        # the module itself, unless every imported name is a submodule of it (then only
        # those are compiled in: ``from formation_env import _numba_cache``)
        target = _module_file(dotted)
        if target and (not names or not all(subs)):
            found.append(target)
    return found


@functools.cache
def dependency_hash(path: str) -> str:
    """SHA-256 over the module at ``path`` and every package module it imports,
    transitively: everything a kernel defined there can compile in."""
    seen: set[str] = set()
    todo = [os.path.abspath(path)]
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        todo.extend(_imports(p))
    h = hashlib.sha256()
    for p in sorted(seen):
        h.update(os.path.relpath(p, _PACKAGE_DIR).encode())
        try:
            with open(p, "rb") as f:
                h.update(f.read())
        except OSError:
            h.update(b"<unreadable>")
    return h.hexdigest()


def _in_package(py_file: str) -> bool:
    try:
        return os.path.commonpath([os.path.abspath(py_file), _PACKAGE_DIR]) == _PACKAGE_DIR
    except ValueError:
        return False


class _NoCache:
    """Stands for a cache directory where none is writable: nothing is read or saved."""

    def __init__(self, py_func: Any) -> None:
        self._lineno = py_func.__code__.co_firstlineno

    def ensure_cache_path(self) -> None:
        return None

    def get_cache_path(self) -> str:
        return os.path.join(_PACKAGE_DIR, "__pycache__")

    def get_source_stamp(self) -> str:
        return ""

    def get_disambiguator(self) -> str:
        return str(self._lineno)


class PackageCacheLocator(caching._CacheLocator):
    """numba's own choice of cache directory, with a dependency-aware freshness stamp.

    Used for the functions of this package only (``from_function`` returns None for
    any other file, and numba's locators then handle it as usual).
    """

    def __init__(self, inner: Any, py_file: str) -> None:
        self._inner = inner
        self._py_file = py_file
        self.uncached = isinstance(inner, _NoCache)

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_source_stamp(self) -> Any:
        return ("formation_env-deps", dependency_hash(self._py_file))

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> PackageCacheLocator | None:
        if not _in_package(py_file):
            return None
        for loc_cls in _IMPL._locator_classes:
            if loc_cls is cls:
                continue
            inner = loc_cls.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner, py_file)
        _warn_once("fallback", CACHE_FALLBACK_WARNING)
        return cls(_NoCache(py_func), py_file)


def _ours(cache: Any) -> PackageCacheLocator | None:
    loc = getattr(getattr(cache, "_impl", None), "locator", None)
    return loc if isinstance(loc, PackageCacheLocator) else None


def _drop_entry(cache: Any) -> None:
    """Delete the index and data files of one function's cache."""
    cf = cache._cache_file
    paths = [cf._index_path]
    paths += glob.glob(cf._data_path(cf._data_name_pattern.replace("{number:d}", "*")))
    for p in paths:
        try:
            os.remove(p)
        except OSError:
            pass


_original_load = caching.Cache.load_overload
_original_save = caching.Cache.save_overload


def _load_overload(self: Any, sig: Any, target_context: Any) -> Any:
    loc = _ours(self)
    if loc is None:
        return _original_load(self, sig, target_context)
    if loc.uncached:
        return None
    try:
        return _original_load(self, sig, target_context)
    except Exception as exc:  # a corrupted entry: any unpickling or rebuild failure
        _warn_once(
            f"corrupt:{self._cache_file._index_path}",
            f"formation_env: dropped a corrupted numba cache entry "
            f"({self._cache_file._index_path}: {type(exc).__name__}); recompiling",
        )
        _drop_entry(self)
        return None


def _save_overload(self: Any, sig: Any, data: Any) -> None:
    loc = _ours(self)
    if loc is None:
        return _original_save(self, sig, data)
    if loc.uncached:
        return None
    try:
        return _original_save(self, sig, data)
    except OSError:  # the directory became unwritable: keep the compiled code, uncached
        _warn_once("fallback", CACHE_FALLBACK_WARNING)
        return None


def install() -> None:
    """Put :class:`PackageCacheLocator` first and guard loading and saving (idempotent)."""
    classes = _IMPL._locator_classes
    if PackageCacheLocator not in classes:
        classes.insert(0, PackageCacheLocator)
    caching.Cache.load_overload = _load_overload
    caching.Cache.save_overload = _save_overload


def is_cached(dispatcher: Any) -> bool:
    """Whether ``dispatcher`` (a ``numba.njit(cache=True)`` function) has a fresh cache
    entry, i.e. will load instead of compiling. Errs on the side of True."""
    try:
        cache = dispatcher._cache
        loc = _ours(cache)
        if loc is not None and loc.uncached:
            return False
        return bool(cache._cache_file._load_index())
    except Exception:
        return True


def announce_if_cold(dispatcher: Any) -> None:
    """Tell the user, once per process, that the kernels are about to compile.

    Why: a cold first step takes half a minute with no output otherwise. The message goes
    to the ``formation_env`` logger (shown on stderr by default, silenced like any log).
    """
    global _announced
    if _announced:
        return
    _announced = True
    if is_cached(dispatcher):
        return
    loc = _ours(getattr(dispatcher, "_cache", None))
    uncached = loc is not None and loc.uncached
    where = "in every process: no writable cache" if uncached else "first run only"
    logging.getLogger("formation_env").warning(
        "formation_env: compiling kernels, about %d s (%s; formation_env.warmup() does it "
        "ahead of time)",
        COLD_START_SECONDS,
        where,
    )


install()
