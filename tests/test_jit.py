"""The glue of robosmc._jit: stack arrays, the kernels' LLVM options, literal calls."""

from __future__ import annotations

import numpy as np
from numba import literally, njit, types

from robosmc import _jit
from robosmc._jit import call_with_literals, kernel_codegen, stack_array


@njit(_nrt=False)
def _use_stack(x):
    a = stack_array(x, (3, 2))
    first = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            first += abs(a[i, j])
            a[i, j] = x[i, j] * 2.0
    total = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            total += a[i, j]
    return first, total, a.shape[0], a.shape[1], a.strides[0], a.strides[1]


def test_stack_array_is_zeroed_c_contiguous_and_private_to_each_call():
    x = np.arange(6.0).reshape(3, 2)
    with kernel_codegen():
        for _ in range(3):  # a fresh zeroed array on every call, whatever the last one left
            first, total, rows, cols, s0, s1 = _use_stack(x)
            assert first == 0.0
            assert total == 2.0 * x.sum()
            assert (rows, cols, s0, s1) == (3, 2, 16, 8)


def test_kernels_compiled_under_kernel_codegen_give_the_same_numbers():
    @njit
    def norm_pow(x):
        acc = 0.0
        for i in range(x.shape[0]):
            acc += x[i] * x[i]
        return acc ** (1.0 / 3.0)

    x = np.linspace(0.1, 2.0, 37)
    plain = norm_pow(x)
    with kernel_codegen():
        again = njit(norm_pow.py_func)(x)
    assert plain == again == norm_pow.py_func(x)


@njit
def _scaled(k, x):
    literally(k)
    return k * x


def test_call_with_literals_calls_the_literal_version_and_keeps_its_entry_point():
    assert call_with_literals(_scaled, (3,), 2.0) == 6.0  # through numba: compiles
    assert call_with_literals(_scaled, (3,), 2.5) == 7.5  # the kept entry point
    assert call_with_literals(_scaled, (4,), 2.0) == 8.0
    literal_values = {
        sig[0].literal_value for sig in _scaled.overloads if isinstance(sig[0], types.Literal)
    }
    assert literal_values == {3, 4}
    kept = [key for key in _jit._LITERAL_ENTRIES if key[0] == id(_scaled)]
    assert sorted(key[1] for key in kept) == [(3,), (4,)]
