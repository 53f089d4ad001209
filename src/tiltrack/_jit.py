"""The project's pure math functions run both as numpy code and inside compiled kernels.

The math (eq. 1-12) is written once, as plain functions of scalars or numpy arrays with no
branches. Called from Python with arrays they run as numpy code (the reference path, with any
leading batch axes); called from a numba kernel they are compiled into it (the fast path). Tests
hold the two equal.
"""

import hashlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar, cast

import numba
from numba import njit
from numba.core.caching import UserProvidedCacheLocator
from numba.extending import register_jitable

F = TypeVar("F", bound=Callable[..., Any])

# A float, or an array of float64 with any batch axes: the math functions take either (numpy
# broadcasting); inside compiled kernels they take floats.
Real = Any
# Inside compiled kernels: a numpy structured record (one trial's state or parameters, its
# fields by name) and a small float64 array (a record's field, a row).
Record = Any
Vector = Any


def kernel_math(function: F) -> F:
    """Mark a pure math function as callable from compiled kernels; it stays plain Python.

    Inside a kernel it is inlined (numba IR), so the compiler sees the whole control step at
    once and computes each sine and cosine that several equations share only once.
    """
    register_jitable(inline="always")(function)
    return function



class ContentCacheLocator(UserProvidedCacheLocator):
    """numba's cache locator for a kernel folder of `compiled_kernel`: the folder is keyed on
    the content of every source (and numba stamps each source by its content), so within it a
    source is found by its folder's name, not by its absolute path. The same math installed
    elsewhere (a wheel beside the source tree, a second venv) then loads the same machine code
    from a shared $TILTRACK_KERNEL_CACHE instead of compiling it again."""

    @classmethod
    def get_suitable_cache_subpath(cls, py_file: str) -> str:
        """The source's folder's name (numba's own: that name and a hash of its full path)."""
        return Path(py_file).parent.name


@contextmanager
def _numba_cache_dir(folder: Path) -> Iterator[None]:
    # Both are read when a kernel is decorated (not in numba's type stubs: B009, B010).
    previous = getattr(numba.config, "CACHE_DIR"), getattr(numba.config, "CACHE_LOCATOR_CLASSES")  # noqa: B009
    setattr(numba.config, "CACHE_DIR", str(folder))  # noqa: B010
    setattr(numba.config, "CACHE_LOCATOR_CLASSES", f"{__name__}.ContentCacheLocator")  # noqa: B010
    try:
        yield
    finally:
        setattr(numba.config, "CACHE_DIR", previous[0])  # noqa: B010
        setattr(numba.config, "CACHE_LOCATOR_CLASSES", previous[1])  # noqa: B010


def compiled_kernel(*sources: ModuleType, parallel: bool = False) -> Callable[[F], F]:
    """A decorator that compiles a kernel (numba, cached on disk) that uses `sources`' math.

    numba's on-disk cache checks only the file that defines a kernel, not the files of the
    math it compiles in; keying the cache folder on every source involved means an edit to any
    of them compiles the kernel afresh instead of loading stale machine code. The folders live
    in the package's __pycache__, or under $TILTRACK_KERNEL_CACHE when it is set.

    Parameters
    ----------
    *sources : module
        Every module whose functions the kernel calls, its own included.
    parallel : bool
        Compile `numba.prange` loops as parallel loops.
    """
    digest = hashlib.sha256(Path(__file__).read_bytes())  # how the math is compiled counts too
    for module in sources:
        digest.update(Path(str(module.__file__)).read_bytes())
    root = os.environ.get("TILTRACK_KERNEL_CACHE") or Path(__file__).parent / "__pycache__"
    folder = Path(root) / f"kernels-{digest.hexdigest()[:16]}"

    def decorate(function: F) -> F:
        # error_model="numpy": a division by zero gives inf or NaN, as in numpy, which the
        # controller's safe stop then refuses; numba's default would raise inside the kernel.
        with _numba_cache_dir(folder):
            kernel = njit(cache=True, nogil=True, parallel=parallel, error_model="numpy")(
                function)
        setattr(kernel, "_tiltrack_cache_folder", folder)  # noqa: B010 (for `is_cached`)
        return cast(F, kernel)

    return decorate


def is_cached(kernel: Callable[..., Any]) -> bool:
    """Whether a kernel of `compiled_kernel` has machine code in its cache (numba then loads
    it in well under a second instead of compiling it, which takes tens of seconds).

    Parameters
    ----------
    kernel : callable
        A kernel `compiled_kernel` made.

    Returns
    -------
    bool
        Its cache holds an index for it (for the argument types it was called with before).
    """
    folder = getattr(kernel, "_tiltrack_cache_folder", None)
    name = getattr(kernel, "__name__", "")
    return folder is not None and any(Path(folder).rglob(f"*.{name}-*.nbi"))
