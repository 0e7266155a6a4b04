"""MuJoCo's engine errors in the compiled loop: caught, as the bindings catch them.

An engine error of MuJoCo (``mju_error``: its stack out of memory, for a model whose
``<size memory>`` is too small for its contacts) does not return to the function that
raised it. The Python bindings install a handler around each of their calls that turns it
into ``mujoco.FatalError``; a C program that calls MuJoCo itself gets MuJoCo's default
handler, which prints the message and ends the process. The compiled MuJoCo loop
(:func:`robosmc.sim.mujoco_loop.mujoco_run`) calls MuJoCo's C functions itself, so it brings
its own handler, in the way C programs do it:

* every MuJoCo call of the kernel goes through a trampoline, ``guarded_call(f, m, d)``
  (``guarded_call_int(f, m, d, n)`` for ``mj_RungeKutta(m, d, 4)``), that marks its frame
  with ``setjmp`` and calls ``f(m, d)``: 0 when ``f`` returned, 1 when MuJoCo raised an
  error inside it;
* the handler, installed as MuJoCo's ``mju_user_error`` for the length of a run
  (:func:`installed`), copies the message and ``longjmp``-s back to the trampoline's frame,
  so that the error does not return into MuJoCo (whose state it leaves as it was when the
  error struck: the run stops there, as a divergence that carries MuJoCo's message).

The three functions are a few lines of LLVM IR (:data:`GUARD_IR`), compiled once per
process by llvmlite (numba's compiler); ``setjmp`` and ``longjmp`` are the C library's. The
jump buffer and the message are one per process, so runs of the compiled loop take a lock
(:data:`LOCK`) and run one at a time (the bindings' own handler is per thread and stays in
charge of every call made through them). Where the C library's ``_setjmp`` is not found
(a platform other than Linux or macOS), :func:`engine_guard` returns ``None`` and the loop is
driven from Python, where the bindings raise ``mujoco.FatalError``.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import threading
from collections.abc import Iterator
from typing import Any, NamedTuple

GUARD_IR = r"""
@robosmc_mj_jmp = global [64 x i64] zeroinitializer, align 16
@robosmc_mj_msg = global [1024 x i8] zeroinitializer, align 16
declare i32 @_setjmp(ptr) returns_twice
declare void @longjmp(ptr, i32) noreturn
declare ptr @strncpy(ptr, ptr, i64)

define void @robosmc_mj_error(ptr %message) {
  %copied = call ptr @strncpy(ptr @robosmc_mj_msg, ptr %message, i64 1023)
  call void @longjmp(ptr @robosmc_mj_jmp, i32 1)
  unreachable
}

define i64 @robosmc_mj_call(ptr %f, ptr %m, ptr %d) {
entry:
  %r = call i32 @_setjmp(ptr @robosmc_mj_jmp) returns_twice
  %ok = icmp eq i32 %r, 0
  br i1 %ok, label %run, label %failed
run:
  call void %f(ptr %m, ptr %d)
  ret i64 0
failed:
  ret i64 1
}

define i64 @robosmc_mj_call_int(ptr %f, ptr %m, ptr %d, i32 %count) {
entry:
  %r = call i32 @_setjmp(ptr @robosmc_mj_jmp) returns_twice
  %ok = icmp eq i32 %r, 0
  br i1 %ok, label %run, label %failed
run:
  call void %f(ptr %m, ptr %d, i32 %count)
  ret i64 0
failed:
  ret i64 1
}
"""
MESSAGE_SIZE = 1024  # bytes of the message kept (MuJoCo's own are shorter)
LOCK = threading.Lock()  # one run of the compiled loop at a time (one jump buffer)


class EngineGuard(NamedTuple):
    """The compiled trampolines and handler, by address (:data:`GUARD_IR`)."""

    call: int  # guarded_call(f, m, d) -> 0, or 1 after an engine error
    call_int: int  # guarded_call_int(f, m, d, count)
    handler: int  # the mju_user_error handler
    message: int  # the address of the last error's message (NUL-terminated)
    slot: Any  # ctypes view of libmujoco's mju_user_error
    engine: Any  # llvmlite's execution engine (kept alive with the code)


@functools.cache
def engine_guard(library: str) -> EngineGuard | None:
    """The guard for the ``libmujoco`` at path ``library``, or ``None`` where it cannot be
    built (no ``_setjmp`` in the C library, no ``mju_user_error`` in MuJoCo's)."""
    try:
        import llvmlite.binding as llvm
        from numba.core import config  # noqa: F401 - numba initializes LLVM

        lib = ctypes.CDLL(library)
        slot = ctypes.c_void_p.in_dll(lib, "mju_user_error")
        libc = ctypes.CDLL(None)
        for name in ("_setjmp", "longjmp", "strncpy"):
            getattr(libc, name)
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        module = llvm.parse_assembly(GUARD_IR)
        module.verify()
        machine = llvm.Target.from_default_triple().create_target_machine()
        engine = llvm.create_mcjit_compiler(module, machine)
        engine.finalize_object()
        return EngineGuard(
            call=engine.get_function_address("robosmc_mj_call"),
            call_int=engine.get_function_address("robosmc_mj_call_int"),
            handler=engine.get_function_address("robosmc_mj_error"),
            message=engine.get_global_value_address("robosmc_mj_msg"),
            slot=slot,
            engine=engine,
        )
    except (OSError, AttributeError, RuntimeError, ValueError, ImportError):
        return None


@contextlib.contextmanager
def installed(guard: EngineGuard) -> Iterator[None]:
    """The guard's handler as MuJoCo's ``mju_user_error`` (and the lock held) meanwhile."""
    with LOCK:
        previous = guard.slot.value
        ctypes.memset(guard.message, 0, MESSAGE_SIZE)
        guard.slot.value = guard.handler
        try:
            yield
        finally:
            guard.slot.value = previous


def last_message(guard: EngineGuard) -> str:
    """The message of the engine error the guard caught last, on one line."""
    text = ctypes.string_at(guard.message).decode("utf-8", errors="replace")
    return " ".join(text.split())
