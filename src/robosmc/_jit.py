"""One source for the maths: the glue between the readable path and the compiled path.

Every model term, law and reference in robosmc is a plain Python function decorated with
:func:`jitable`. Called from Python it *is* that plain function (the readable path); called
from a function compiled with :func:`compile_kernel` numba compiles the very same source
into the kernel (the fast path). Nothing is written twice.

Kernels follow one convention: inputs first, preallocated output arrays last, no allocation
inside the per-step work, so that the compiled loop runs at near-C speed.

Compiled kernels are cached on disk keyed on the code of every source file they can compile
in (:func:`kernel_stamp`, :func:`compile_kernel`), so that a cached kernel is never older
than the code it compiles, and an edit elsewhere (plots, reports, docstrings) keeps it.

numba internals relied on (``numba.core.caching`` of numba 0.68, pinned in
``pyproject.toml``): ``FunctionCache`` and its ``_impl_class`` attribute,
``CompileResultCacheImpl`` and its ``_locator`` attribute, the locator interface of
``_CacheLocator`` (``ensure_cache_path``, ``get_cache_path``, ``get_source_stamp``,
``get_disambiguator``), and the dispatcher's ``_cache`` attribute (what
``Dispatcher.enable_caching`` sets). The LLVM options of :func:`kernel_codegen` rely on
``llvmlite.binding.set_option``.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import llvmlite
import llvmlite.binding as llvm
import llvmlite.ir as llvmir
import numba
import numpy as np
from numba import njit, typeof, types
from numba.core import cgutils
from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator
from numba.extending import intrinsic, overload, register_jitable
from numba.np.arrayobj import make_array, populate_array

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
    which costs about a tenth of a batched run (measured beside the C loop of
    ``benchmarks/c_baseline.py``).
    Inlining happens in LLVM, after numba's typing, so it changes neither typing nor
    floating-point results.
    """
    register_jitable(forceinline=True)(func)
    func.__robosmc_jitable__ = True  # type: ignore[attr-defined]
    return func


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


# --------------------------------------------------------------------------- the cache

_PACKAGE_ROOT = Path(__file__).resolve().parent


def _module_file(name: str) -> Path | None:
    """The source file of the ``robosmc`` module ``name``, or None for any other module."""
    parts = name.split(".")
    if parts[0] != "robosmc":
        return None
    base = _PACKAGE_ROOT.joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    """``tree`` without the docstrings of its module, classes and functions."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return tree


@functools.cache
def _source_facts(path: Path, package: str) -> tuple[str, frozenset[str]]:
    """The code digest of one source file and the ``robosmc`` modules it imports.

    The digest hashes the file's syntax tree without docstrings, comments or positions
    (``ast.dump`` without attributes): an edit to prose or layout leaves it as it was, an
    edit to code does not. The imports are every ``import`` and ``from ... import`` of the
    file, at module level or inside functions (lazy imports), resolved against ``package``
    (the file's package, for relative imports); ``from robosmc.x import y`` names the
    submodule ``robosmc.x.y`` where there is one, else ``robosmc.x``.
    """
    tree = ast.parse(path.read_bytes(), filename=str(path))
    imports: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*head, *([node.module] if node.module else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                imports.add(sub if _module_file(sub) is not None else base)
    dump = ast.dump(_strip_docstrings(tree), include_attributes=False)
    digest = hashlib.sha256(dump.encode()).hexdigest()
    return digest, frozenset(m for m in imports if _module_file(m) is not None)


def _package_of(path: Path, module: str) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def compiled_modules(func: Callable) -> dict[str, Path]:
    """The source files a kernel can compile in: its own and the ``robosmc`` modules it reaches.

    Starting from the file that defines ``func``, follows every import of a ``robosmc``
    module (lazy imports included, see :func:`_source_facts`) transitively. A function that
    a kernel compiles in is reached by name from the kernel's module through these imports,
    so the set holds every source that can change the compiled code; modules outside it
    (plots, reports, the command line) cannot.

    Returns
    -------
    dict of str to Path
        Module name (``"<kernel>"`` for the kernel's own file) to its source file.
    """
    own = Path(inspect.getsourcefile(func) or "").resolve()
    module = getattr(func, "__module__", "") or ""
    found: dict[str, Path] = {"<kernel>": own}
    todo = sorted(_source_facts(own, _package_of(own, module))[1])
    while todo:
        name = todo.pop()
        if name in found:
            continue
        path = _module_file(name)
        assert path is not None
        found[name] = path
        todo.extend(sorted(_source_facts(path, _package_of(path, name))[1] - found.keys()))
    return found


def kernel_stamp(func: Callable) -> str:
    """A sha256 of the code of every source file a kernel compiles in.

    Hashes, in a fixed order, the code digest (:func:`_source_facts`: syntax without
    docstrings, comments or positions) of each file of :func:`compiled_modules`, together
    with the versions of numba and llvmlite. Files are read once per process, at the first
    kernel's definition: a file edited while a process runs is seen by the next process.

    Parameters
    ----------
    func : callable
        The kernel's plain Python function.

    Returns
    -------
    str
        The hex digest.
    """
    digest = hashlib.sha256()
    digest.update(f"numba {numba.__version__} llvmlite {llvmlite.__version__}".encode())
    for name, path in sorted(compiled_modules(func).items()):
        module = func.__module__ if name == "<kernel>" else name
        code, _ = _source_facts(path, _package_of(path, module or ""))
        digest.update(f"\0{name}\0{code}".encode())
    return digest.hexdigest()


class _KernelStampLocator(_CacheLocator):
    """numba's locator for a kernel, its source stamp the code of every file it compiles in.

    numba's own stamp is the modification time and size of the one file that defines the
    compiled function; the functions it compiles in from other modules are not in it, and a
    touch or a fresh checkout of unchanged code invalidates it. Here the stamp is
    :func:`kernel_stamp`: the index of a kernel cached under another version of the code of
    any module it can compile in no longer matches, and the kernel is compiled again; an
    edit to a module it cannot reach, or to prose only, keeps the cache.
    """

    def __init__(self, inner: _CacheLocator, py_func: Callable) -> None:
        self._inner = inner
        self._stamp = kernel_stamp(py_func)

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_source_stamp(self) -> str:
        return self._stamp

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()


class _KernelCacheImpl(CompileResultCacheImpl):
    """numba's cache of compile results, with the locator of :class:`_KernelStampLocator`."""

    def __init__(self, py_func: Callable) -> None:
        super().__init__(py_func)
        self._locator = _KernelStampLocator(self._locator, py_func)


class KernelCache(FunctionCache):
    """numba's on-disk cache of a kernel, invalidated by an edit to the code it compiles in.

    Files, folders and index keys are numba's own (``cache=True``); only the source stamp
    stored in the index differs (:class:`_KernelStampLocator`).
    """

    _impl_class = _KernelCacheImpl


def compile_kernel(func: F) -> F:
    """Compile ``func`` with numba (``nopython``, ``nogil``, no runtime), cached on disk.

    Kernels take every buffer as an argument and allocate nothing, so they are compiled
    without numba's runtime (``_nrt=False``): no atomic reference counting of array views
    in the per-step loop, which otherwise costs a third of its time.

    Division follows IEEE arithmetic, as numpy's does (``error_model="numpy"``): ``x / 0``
    is ±inf or NaN, never an exception. A singular mass matrix then makes the state
    non-finite, which the loop reports as a divergence on every compiled path; and a loop
    that divides (the exponential of :mod:`robosmc._vmath`) stays vectorizable, where
    Python's error model would put a zero test and a raise in it.

    The cache (:class:`KernelCache`) is keyed, besides numba's own key (signature, target
    CPU, the function's bytecode, numba's version), on :func:`kernel_stamp`: the kernels
    compile in functions from across the package, and an edit to the code of any module
    they reach compiles the kernel again instead of running the version cached before.

    Parameters
    ----------
    func : callable
        The kernel, a plain Python function in numba's subset.

    Returns
    -------
    numba dispatcher
        The compiled kernel. It keeps the plain function as ``.py_func``: that is the
        readable reference path, and tests hold the two together.
    """
    dispatcher = njit(nogil=True, _nrt=False, error_model="numpy")(func)
    dispatcher._cache = KernelCache(dispatcher.py_func)
    return dispatcher


# --------------------------------------------------------------------------- stack arrays


@intrinsic
def stack_array(typingctx, like, shape):
    """A zeroed C-contiguous array of ``shape`` with the dtype of ``like``, on the stack.

    For compiled kernels only (a numba intrinsic), called inline in the kernel that uses the
    array: ``shape`` must be a tuple of literal integers. The array lives in the kernel's
    stack frame, needs no runtime (kernels compile with ``_nrt=False``) and, once LLVM sees
    only constant indices into it, is promoted to registers. The batched engine copies a
    scenario's state into such arrays for each block, so that the loop runs on registers
    instead of on strided views of the batch's buffers, which LLVM must assume may alias
    every other array.
    """
    if not isinstance(like, types.Array):
        return None
    if not (
        isinstance(shape, types.BaseTuple)
        and all(isinstance(t, types.IntegerLiteral) for t in shape.types)
    ):
        return None
    dims = tuple(t.literal_value for t in shape.types)
    array_type = types.Array(like.dtype, len(dims), "C")

    def codegen(context, builder, signature, args):
        ary = make_array(array_type)(context, builder)
        dtype = context.get_data_type(like.dtype)
        itemsize = context.get_abi_sizeof(dtype)
        count = max(int(np.prod(dims)), 1)
        block = cgutils.alloca_once(builder, llvmir.ArrayType(dtype, count), zfill=True)
        data = builder.bitcast(block, dtype.as_pointer())
        strides, step = [], itemsize
        for d in reversed(dims):
            strides.insert(0, step)
            step *= d
        intp = types.intp
        populate_array(
            ary,
            data=data,
            shape=[context.get_constant(intp, d) for d in dims],
            strides=[context.get_constant(intp, s) for s in strides],
            itemsize=context.get_constant(intp, itemsize),
            meminfo=None,
        )
        return ary._getvalue()

    return array_type(like, shape), codegen


@jitable
def copy1(dst, src, like):
    """``dst[:] = src`` over the shape of ``like``.

    ``like`` is the stack array of the copy (:func:`stack_array`), given so that the loop
    bounds are constants whichever way the copy goes.
    """
    for i in range(like.shape[0]):
        dst[i] = src[i]


@jitable
def copy2(dst, src, like):
    """``dst[:, :] = src`` over the shape of ``like``."""
    for i in range(like.shape[0]):
        for j in range(like.shape[1]):
            dst[i, j] = src[i, j]


@jitable
def copy3(dst, src, like):
    """``dst[:, :, :] = src`` over the shape of ``like``."""
    for i in range(like.shape[0]):
        for j in range(like.shape[1]):
            for c in range(like.shape[2]):
                dst[i, j, c] = src[i, j, c]


# --------------------------------------------------------------------------- LLVM options


@contextmanager
def kernel_codegen() -> Iterator[None]:
    """LLVM options under which the loop kernels are compiled (on a cache miss).

    * Runtime and partial loop unrolling are turned off: LLVM would otherwise unroll each
      small kernel's loop over the joints for an unknown length before inlining it, leaving
      remainder ("epil") loops that it never unrolls again, even where the length is a
      constant (the batched engine's two-link loop); with them, the loop's vectors cannot be
      promoted to registers and the lane loop does not vectorize.
    * The full-unroll threshold is raised from 300 to 5000: the measurement noise's loop
      over the joints (two Box–Muller draws per joint) is larger than 300, stays a loop
      inside the lane loop, and the lane loop then does not vectorize.
    * The vectorizer may emit up to 1000 runtime alias checks (LLVM: 8 comparisons, 100
      merged pointers, 128 checks): with the hardware stages on, the lane loop touches
      more stack arrays than LLVM's defaults let it check, and stays scalar (measured: the
      lanes' throughput with every hardware stage on, ``robosmc bench --hardware``, rises
      some 3.5x with them). The checks run once per entry of the lane loop.

    The options are process-wide in LLVM, so they are set only around robosmc's kernel
    calls and reset afterwards to LLVM's defaults on x86 at -O3; numba code that another
    thread compiles meanwhile sees them too (harmless: they only change how loops unroll
    and when they vectorize). numba's cache does not key on them: a kernel cached before
    is used as it was.
    """
    for option, (kernel, _) in _KERNEL_OPTIONS.items():
        llvm.set_option("robosmc", f"-{option}={kernel}")
    try:
        yield
    finally:
        for option, (_, default) in _KERNEL_OPTIONS.items():
            llvm.set_option("robosmc", f"-{option}={default}")


# LLVM option: (its value for the kernels, LLVM's default on x86 at -O3).
_KERNEL_OPTIONS = {
    "unroll-runtime": ("false", "true"),
    "unroll-allow-partial": ("false", "true"),
    "unroll-threshold": ("5000", "300"),
    "runtime-memory-check-threshold": ("1000", "8"),
    "memory-check-merge-threshold": ("1000", "100"),
    "vectorize-memory-check-threshold": ("1000", "128"),
}


# --------------------------------------------------------------------------- literal calls

_LITERAL_ENTRIES: dict[tuple, Callable] = {}


def call_with_literals(dispatcher: Any, literals: tuple[int, ...], *args: Any) -> Any:
    """Call ``dispatcher(*literals, *args)``, its leading arguments typed as literals.

    A kernel that asks for literal arguments (``numba.literally``) is typed with plain
    integers first at every call: numba starts a compilation, learns that it must use
    literals and only then finds the compiled version, about 16 ms per call (measured with
    ``cProfile`` on ``simulate_batch``), which a batch pays once per block. This helper
    calls through numba once per literal values and argument types, then keeps the compiled
    entry point and calls it directly.

    Parameters
    ----------
    dispatcher : numba dispatcher
        A kernel whose leading arguments it turns into literals with ``numba.literally``.
    literals : tuple of int
        The values of those leading arguments.
    *args
        The other arguments.
    """
    key = (id(dispatcher), literals, tuple(typeof(a) for a in args))
    entry = _LITERAL_ENTRIES.get(key)
    if entry is not None:
        return entry(*literals, *args)
    result = dispatcher(*literals, *args)
    for signature, compiled in dispatcher.overloads.items():
        head, tail = signature[: len(literals)], signature[len(literals) :]
        if (
            all(
                isinstance(t, types.IntegerLiteral) and t.literal_value == v
                for t, v in zip(head, literals, strict=True)
            )
            and tuple(tail) == key[2]
        ):
            _LITERAL_ENTRIES[key] = compiled.entry_point
            break
    return result
