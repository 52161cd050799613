"""Each flock's random stream: counter-based words and the normals and uniforms drawn from them.

Word n of stream ``key`` is a pure function of (key, n) (SplitMix64), so any number of a
flock's stream is known without drawing those before it, and flocks are independent of
the batch they run in.  Normals come from a 256-layer ziggurat, one word each 99 % of
the time.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from flockenv.jit import jit

__all__ = ["draw", "word", "unit_float", "standard_normal"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@jit(inline="always")
def word(key, n):
    """The n-th 64-bit word of stream ``key``: SplitMix64 (Steele, Lea and Flood 2014)."""
    z = key + (n + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@jit(inline="always")
def unit_float(w):
    """A word as a double in [0, 1)."""
    return (w >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def _ziggurat_tables():
    """The 256-layer ziggurat of the standard normal (Marsaglia and Tsang 2000), for
    52-bit integer draws: acceptance bounds ``ki``, widths ``wi`` and heights ``fi``."""
    dn = tn = 3.6541528853610088
    vn = 4.92867323399e-3
    m = 2.0 ** 52
    ki, wi, fi = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    q = vn / math.exp(-0.5 * dn * dn)
    ki[0], ki[1] = np.uint64((dn / q) * m), 0
    wi[0], wi[255] = q / m, dn / m
    fi[0], fi[255] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64((dn / tn) * m)
        tn = dn
        fi[i] = math.exp(-0.5 * dn * dn)
        wi[i] = dn / m
    return ki, wi, fi


_ZIG_R = 3.6541528853610088
_ZIG_KI, _ZIG_WI, _ZIG_FI = _ziggurat_tables()


@intrinsic
def _signed(typingctx, x, sign):
    """Double ``x`` (not negative) with its sign bit set to ``sign`` (a uint64, 0 or 1):
    ``x`` or ``-x``, as a bit."""
    def codegen(context, builder, signature, args):
        bits = builder.bitcast(args[0], context.get_value_type(types.uint64))
        top = builder.shl(args[1], context.get_constant(types.uint64, 63))
        return builder.bitcast(builder.xor(bits, top), context.get_value_type(types.float64))
    return types.float64(types.float64, types.uint64), codegen


@jit(inline="always")
def _rectangle(w):
    """Word ``w`` as a ziggurat draw: (layer, value, negative, inside the layer's rectangle)."""
    layer = int(w & np.uint64(0xFF))
    w >>= np.uint64(8)
    sign = w & np.uint64(1)
    magnitude = (w >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
    x = magnitude * _ZIG_WI[layer]
    # The sign as a bit (the same bits as -x or x, and as x times exactly 1 or -1), not a
    # branch: a random sign mispredicts half the time, and that took two thirds of a draw.
    return layer, _signed(x, sign), sign != np.uint64(0), magnitude < _ZIG_KI[layer]


@jit
def _normal_rest(key, n, layer, x, negative):
    """The rare part of :func:`standard_normal`, kept out of line: the draw (layer ``layer``, value
    ``x``) fell outside its rectangle; finish it in the wedge or the tail, or draw again."""
    heights = _ZIG_FI
    while True:
        if layer == 0:  # the tail beyond R
            while True:
                xx = -math.log1p(-unit_float(word(key, n))) / _ZIG_R
                yy = -math.log1p(-unit_float(word(key, n + np.uint64(1))))
                n += np.uint64(2)
                if yy + yy > xx * xx:
                    return (-(_ZIG_R + xx) if negative else _ZIG_R + xx), n
        u = unit_float(word(key, n))
        n += np.uint64(1)
        if (heights[layer - 1] - heights[layer]) * u + heights[layer] < math.exp(-0.5 * x * x):
            return x, n
        layer, x, negative, inside = _rectangle(word(key, n))
        n += np.uint64(1)
        if inside:
            return x, n


@jit(inline="always")
def standard_normal(key, n):
    """A standard normal from words ``n, n + 1, ...`` of stream ``key``: (value, next n).
    One word 99 % of the time (the ziggurat's rectangles), a few more in the wedges and
    the tail."""
    layer, x, negative, inside = _rectangle(word(key, n))
    if inside:
        return x, n + np.uint64(1)
    return _normal_rest(key, n + np.uint64(1), layer, x, negative)


def draw(key, counter, normal, uniform):
    """Fill flock b's rows of ``normal`` (standard normals) and ``uniform`` ([0, 1)) with
    the next words of its stream ``key[b]``, from word ``counter[b]`` on; advance
    ``counter``.  Each flock's numbers depend only on its key and counter."""
    B, n_normal = normal.shape
    n_uniform = uniform.shape[1]
    for b in numba.prange(B):
        k, n = key[b], counter[b]
        for i in range(n_normal):
            normal[b, i], n = standard_normal(k, n)
        for i in range(n_uniform):
            uniform[b, i] = unit_float(word(k, n + np.uint64(i)))
        counter[b] = n + np.uint64(n_uniform)
