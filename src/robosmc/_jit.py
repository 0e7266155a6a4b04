"""One source for the maths: the glue between the readable path and the compiled path.

Every model term, law and reference in robosmc is a plain Python function decorated with
:func:`jitable`. Called from Python it *is* that plain function (the readable path); called
from a function compiled with :func:`compile_kernel` numba compiles the very same source
into the kernel (the fast path). Nothing is written twice.

Kernels follow one convention: inputs first, preallocated output arrays last, no allocation
inside the per-step work, so that the compiled loop runs at near-C speed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from numba import njit
from numba.extending import overload, register_jitable

F = TypeVar("F", bound=Callable)


def jitable(func: F) -> F:
    """Mark ``func`` as callable both from Python and from compiled kernels.

    Parameters
    ----------
    func : callable
        A function written in the numba-compatible subset of Python (scalars, ``math``,
        indexing into numpy arrays).

    Returns
    -------
    callable
        ``func`` itself, registered with numba so that compiled kernels compile it in.

    Notes
    -----
    The compiled function is marked ``alwaysinline`` for LLVM (numba's ``forceinline``),
    so a kernel becomes one function: LLVM's own heuristics leave the sampled-data loop,
    the laws and the metric updates as calls that pass every array as a dozen scalars,
    which costs about a tenth of a batched run (measured in ``benchmarks/bench_batch.py``).
    Inlining happens in LLVM, after numba's typing, so it changes neither typing nor
    floating-point results.
    """
    return register_jitable(forceinline=True)(func)


def jitable_literal(func: F) -> F:
    """:func:`jitable`, but typed with literal arguments where the caller has them.

    Called from a kernel that holds an argument as a compile-time literal (see
    ``numba.literally``), numba compiles a version of ``func`` for that value and prunes the
    branches on it: the batched engine compiles one loop per law this way, without the
    dispatch over the four laws in its per-step work. From Python it is ``func`` itself.
    """

    @overload(func, prefer_literal=True, strict=False, jit_options={"forceinline": True})
    def _typed_with_literals(*args, **kwargs):
        return func

    return func


def compile_kernel(func: F) -> F:
    """Compile ``func`` with numba (``nopython``, ``cache=True``, no runtime).

    Kernels take every buffer as an argument and allocate nothing, so they are compiled
    without numba's runtime (``_nrt=False``): no atomic reference counting of array views
    in the per-step loop, which otherwise costs a third of its time.

    The returned dispatcher keeps the plain function as ``.py_func``: that is the readable
    reference path, and tests hold the two together.
    """
    return njit(cache=True, nogil=True, _nrt=False)(func)
