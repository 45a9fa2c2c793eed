"""The numba shim of every compiled kernel: ``numba.njit`` when numba is installed, else a
stand-in under which the kernels run as plain Python (same results, far slower).

A module of its own, importing nothing of the package, so that any core module (the belief
graph's merge index included) can compile kernels without an import cycle.
"""

from __future__ import annotations

try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is absent
    def njit(*_args, **_kwargs):
        """Stand-in for ``numba.njit``: the kernels run as plain Python."""
        return lambda function: function

__all__ = ["njit"]
