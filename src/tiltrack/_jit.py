"""The project's pure math functions run both as numpy code and inside compiled kernels.

The math (eq. 1-12) is written once, as plain functions of scalars or numpy arrays with no
branches. Called from Python with arrays they run as numpy code (the reference path, with any
leading batch axes); called from a numba kernel they are compiled into it (the fast path). Tests
hold the two equal.
"""

from collections.abc import Callable
from typing import Any, TypeVar

from numba.extending import register_jitable

F = TypeVar("F", bound=Callable[..., Any])

# A float, or an array of float64 with any batch axes: the math functions take either (numpy
# broadcasting); inside compiled kernels they take floats.
Real = Any


def kernel_math(function: F) -> F:
    """Mark a pure math function as callable from compiled kernels; it stays plain Python."""
    register_jitable(function)
    return function
