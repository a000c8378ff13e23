"""float32 exp, sigmoid and tanh for numba loops that LLVM can vectorize.

numba lowers math.exp / math.tanh to one libm call per element, which blocks vectorization
(about 6 ns an element here, five times torch's vectorized ops). These use only arithmetic,
floor, compare-select and an integer-to-float bit cast, so a loop over them becomes SIMD code.
Accuracy: exp within a few float32 ulp (Cody-Waite reduction, degree-7 Taylor polynomial on
|r| ≤ ln2/2, truncation below 1e-8); tanh within a few ulp.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

F = np.float32
_LOG2E = F(1.4426950408889634)
# ln 2 split so that k·_LN2_HI is exact for |k| < 2^15: the reduction r = x − k·ln2 keeps
# float32 precision (Cody and Waite).
_LN2_HI = F(0.693359375)
_LN2_LO = F(-2.1219444005469058e-4)
_X_MIN, _X_MAX = F(-87.0), F(88.0)  # 2^k stays a normal float32
_HALF, _ONE, _TWO = F(0.5), F(1.0), F(2.0)
_C2, _C3, _C4, _C5, _C6, _C7 = (F(1.0 / f) for f in (2, 6, 24, 120, 720, 5040))  # 1/n!
# tanh near 0: its Taylor series, where 1 − 2/(e^{2x} + 1) would cancel.
_TANH_SMALL = F(0.25)
_T3, _T5, _T7, _T9 = F(-1.0 / 3), F(2.0 / 15), F(-17.0 / 315), F(62.0 / 2835)
_EXP_BIAS = np.int32(127)


@intrinsic
def _int_bits_as_f32(typingctx, bits):
    """Reinterpret an int32's bits as a float32 (LLVM bitcast, vectorizes)."""
    sig = types.float32(types.int32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float32))

    return sig, codegen


@njit(inline="always", error_model="numpy")
def expf(x):
    x = min(max(x, _X_MIN), _X_MAX)
    k = np.floor(x * _LOG2E + _HALF)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    p = _ONE + r * (_ONE + r * (_C2 + r * (_C3 + r * (_C4 + r * (_C5 + r * (_C6 + r * _C7))))))
    return p * _int_bits_as_f32((np.int32(k) + _EXP_BIAS) << 23)


@njit(inline="always", error_model="numpy")
def sigmoid(x):
    return _ONE / (_ONE + expf(-x))


@njit(inline="always", error_model="numpy")
def tanh(x):
    ax = abs(x)
    x2 = x * x
    small = ax * (_ONE + x2 * (_T3 + x2 * (_T5 + x2 * (_T7 + x2 * _T9))))
    big = _ONE - _TWO / (expf(_TWO * ax) + _ONE)
    t = small if ax < _TANH_SMALL else big
    return t if x >= 0 else -t
