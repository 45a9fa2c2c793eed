"""The numba shim of every compiled kernel: ``numba.njit`` when numba is installed, else a
stand-in under which the kernels run as plain Python (same results, far slower).

Every kernel is compiled with ``nogil=True``: it touches no Python object, so while it runs
other threads go on -- the classifier node's executor keeps taking reports while its planning
thread searches, and :func:`~activeclass_ros.core.expansion_kernel.merge_layer` splits a large
layer's buckets between threads.

A kernel compiled with ``cache=True`` is loaded from numba's on-disk cache by
:class:`_QuickLoadCache`: numba's own loader first refreshes the whole CPU target context --
it imports every extension registry numba has (typed containers, linear algebra and with it
scipy's BLAS, random generators, ...), about 0.45 s of a fresh process on this project's
2-core machine, which is most of a cold ``activeclass solve`` -- although running code loaded
from the cache needs only numba's runtime (NRT) initialised: the code is machine code whose
external symbols are numba's C helpers, registered when the target context was created, and
the NRT's, registered by that initialisation.  A cache miss is compiled as usual (numba's
compiler refreshes the context itself), so only loading is shortened.

numba keys a cached kernel by its own source file only, but a kernel's machine code also holds
the kernels it calls and the module constants it reads, from other files: after an edit of
``kernels.sample_child`` the cached ``mcts_kernel.search_kernel`` still ran the old one.  So
:class:`_QuickLoadCache` adds to the key a digest of :data:`KERNEL_SOURCES`, the files a
kernel's code or constants can come from; editing one of them (or installing another version)
recompiles what is used next instead of loading stale code.

A module of its own, importing nothing of the package, so that any core module (the belief
graph's merge index included) can compile kernels without an import cycle.
"""

from __future__ import annotations

import hashlib
import sys
from functools import lru_cache
from pathlib import Path

#: The package's files (relative to it) that define compiled kernels or that such a file imports
#: names from (kernels and constants compiled into the callers); test_startup.py checks the list.
KERNEL_SOURCES = ("core/ams_kernel.py", "core/belief_graph.py", "core/exact.py", "core/expansion_kernel.py",
                  "core/jit.py", "core/kernels.py", "core/mcts_kernel.py", "core/merge_index_kernel.py",
                  "core/node_merge.py", "core/outcome.py", "core/problem.py", "domains/wildlife_kernels.py")


@lru_cache(maxsize=1)
def kernel_sources_digest() -> str:
    """SHA-256 of the :data:`KERNEL_SOURCES` files, in order (read once per process)."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for name in KERNEL_SOURCES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()


def _import_numba() -> None:
    """``import numba``, without the ``coverage`` import numba makes when coverage is installed.

    numba imports ``coverage`` (when installed: the test tools put it in this project's
    environment) only to report compiled lines to a coverage measurement running in the
    process; 70-85 ms of CPU of a cold start here, a fifth of numba's own import.  A running
    measurement has imported ``coverage`` already (``coverage run``, pytest-cov, the
    ``COVERAGE_PROCESS_START`` hook), and then numba is imported as usual; otherwise numba
    sees no coverage package, for this process.
    """
    if "coverage" in sys.modules:
        import numba  # noqa: F401
        return
    sys.modules["coverage"] = None  # an ImportError for numba.misc.coverage_support
    try:
        import numba  # noqa: F401
    finally:
        del sys.modules["coverage"]


try:
    _import_numba()
    from numba import njit as _numba_njit
    from numba.core.caching import FunctionCache as _FunctionCache
    from numba.core.runtime import rtsys as _rtsys
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba_njit = None
else:
    class _QuickLoadCache(_FunctionCache):
        """numba's cache of one kernel, loading without refreshing the target context and keyed
        by the kernel sources too (above)."""

        def load_overload(self, sig, target_context):
            _rtsys.initialize(target_context)  # once per process; the loaded code calls the NRT
            with self._guard_against_spurious_io_errors():  # as numba's (Windows sharing errors)
                return self._load_overload(sig, target_context)

        def _index_key(self, sig, codegen):
            return (*super()._index_key(sig, codegen), kernel_sources_digest())


def njit(*args, **kwargs):
    """``numba.njit(*args, nogil=True, **kwargs)``, loading from the cache with
    :class:`_QuickLoadCache` when ``cache=True``; without numba, a decorator that leaves the
    function as it is."""
    if _numba_njit is None:
        return lambda function: function
    if args and callable(args[0]):  # bare @njit
        return njit(*args[1:], **kwargs)(args[0])
    kwargs.setdefault("nogil", True)
    decorate = _numba_njit(*args, **kwargs)
    if not kwargs.get("cache"):
        return decorate

    def cached(function):
        dispatcher = decorate(function)
        dispatcher._cache = _QuickLoadCache(dispatcher.py_func)
        return dispatcher

    return cached


__all__ = ["njit"]
