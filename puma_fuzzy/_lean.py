"""``lean``: numba's njit, cached, without reference counting (``_nrt=False``).

For compiled code that allocates nothing and returns no new array (the simulation kernel, its
helpers, the fuzzy engine's per-sample kernels): there, the atomic reference counts of array
arguments and views cost more than the arithmetic. Numba compiles a function's callees with
its flags, so everything a lean function calls is lean too (no object mode, no allocation).
"""

from __future__ import annotations

from typing import Any

from numba import njit

__all__ = ["lean"]


def lean(fn: Any = None, **options: Any) -> Any:
    """``@lean`` or ``@lean(signature, error_model=...)``: njit(cache=True, _nrt=False)."""
    if fn is not None and callable(fn) and not options:
        return njit(cache=True, _nrt=False)(fn)  # type: ignore[call-overload]
    if fn is not None:
        options["signature_or_function"] = fn
    return njit(cache=True, _nrt=False, **options)  # type: ignore[call-overload]
