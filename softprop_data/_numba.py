"""numba's ``njit`` for the package's compiled kernels, imported only by them (numba takes a moment to import)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

__all__ = ["exact_jit"]

_F = TypeVar("_F", bound=Callable[..., Any])


def exact_jit(function: _F) -> _F:
    """``numba.njit`` without ``fastmath`` (no reassociation, no contraction into FMAs: each operation IEEE-rounded
    as numpy rounds it, on every CPU), cached on disk (compiled once per machine and CPU), releasing the GIL; typed
    as the function it compiles."""
    return cast(_F, numba.njit(cache=True, nogil=True)(function))
