"""The numba shim of every compiled kernel: ``numba.njit`` when numba is installed, else a
stand-in under which the kernels run as plain Python (same results, far slower).

Every kernel is compiled with ``nogil=True``: it touches no Python object, so while it runs
other threads go on -- the classifier node's executor keeps taking reports while its planning
thread searches, and :func:`~activeclass_ros.core.expansion_kernel.merge_layer` splits a large
layer's buckets between threads.

A module of its own, importing nothing of the package, so that any core module (the belief
graph's merge index included) can compile kernels without an import cycle.
"""

from __future__ import annotations

try:
    from numba import njit as _numba_njit
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba_njit = None


def njit(*args, **kwargs):
    """``numba.njit(*args, nogil=True, **kwargs)``; without numba, a decorator that leaves the
    function as it is."""
    if _numba_njit is None:
        return lambda function: function
    kwargs.setdefault("nogil", True)
    return _numba_njit(*args, **kwargs)


__all__ = ["njit"]
