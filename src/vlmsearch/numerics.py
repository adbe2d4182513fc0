"""Numerics that decide: sums in a fixed order, and scores compared after quantization.

Every decision of an episode — the planner's argmax, the stop and the declaration, the query
policy, the embedded VLM's answer text — must be a function of the seed and the arguments
alone, on any machine. Two things break that in plain NumPy code:

* **BLAS.** ``a @ b``, ``np.dot``, ``np.linalg.norm``, ``np.convolve`` and optimized
  ``np.einsum`` call OpenBLAS, whose kernels (picked per CPU, or by ``OPENBLAS_CORETYPE``)
  and thread split sum in different orders, so results differ in the last bits between
  machines. On decision paths the project never calls them: `fdot` multiplies elementwise
  (each product correctly rounded, as IEEE 754 fixes it) and sums with ``np.sum``, whose
  pairwise order depends only on the array's shape and layout — the same under every SIMD
  level.
* **Transcendental functions.** NumPy's SIMD ``exp``/``log``/``sin``/``cos`` differ from the
  scalar C library by an ulp or so, and which one runs depends on the CPU (float32 at every
  level; float64 on AVX-512). Small tables are therefore computed with the scalar `math`
  functions, and no float32 transcendental call feeds a decision.

What cannot be made bit-exact that way (a float64 ``log2`` over a belief, evaluated by a
SIMD loop on one machine and by the C library on another) is absorbed where it is compared:
scores are rounded to multiples of 2**-SCORE_BITS before an argmax (`quantize`,
`argmax_first`), so values equal up to a few ulps compare equal and the tie goes to the
lowest index. With SCORE_BITS = 24 (6e-8 bits of information, far below anything a
decision should turn on), a machine difference of ~1e-15 changes a comparison only when a
score falls within 1e-15 of a rounding boundary: about once in 10^7 decisions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SCORE_BITS",
    "argmax_first",
    "argsort_desc",
    "fdot",
    "order_quantile",
    "quantize",
    "scalar_atan2",
    "table_cos_sin",
]

#: Scores are compared as integers of 2**-SCORE_BITS (bits of expected information).
SCORE_BITS = 24
_SCALE = float(2**SCORE_BITS)


def fdot(a: ArrayLike, b: ArrayLike, axis: int = -1) -> NDArray[Any]:
    """Σ a·b along `axis` in a fixed order, without BLAS (broadcasting like ``*``).

    Each product is correctly rounded (IEEE 754: the same on every CPU), and ``np.sum``'s
    pairwise order depends only on the operand's shape and layout, so the result is the
    same on every CPU and BLAS kernel.
    """
    return np.sum(np.multiply(a, b), axis=axis)


def quantize(score: ArrayLike) -> NDArray[np.float64]:
    """`score` rounded to the nearest multiple of 2**-SCORE_BITS (ties to even).

    Multiplying by a power of two is exact, so the rounding is the only change; non-finite
    values (a -inf mask) pass through.
    """
    return np.rint(np.multiply(score, _SCALE, dtype=np.float64))


def argmax_first(score: ArrayLike, feasible: ArrayLike | None = None) -> int:
    """Index of the largest quantized score (among `feasible`); ties go to the lowest index.

    The same index as ``np.argmax(np.where(feasible, quantize(score), -inf))``, but only the
    scores within two quanta of the maximum are quantized (every score that rounds to the
    largest value is within one): one extra pass over the scores instead of three.
    """
    s = np.asarray(score, dtype=np.float64)
    if feasible is not None:
        s = np.where(feasible, s, -np.inf)
    s = s.ravel()
    top = s.max()
    if not np.isfinite(top):
        return int(np.argmax(s))
    near = np.flatnonzero(s >= top - 2.0 / _SCALE)
    return int(near[np.argmax(quantize(s[near]))])


def argsort_desc(score: ArrayLike) -> NDArray[np.intp]:
    """Indices by decreasing quantized score, ties by increasing index (a stable order)."""
    return np.argsort(-quantize(score), kind="stable")


def order_quantile(x: NDArray[Any], q: float) -> float:
    """The q-quantile of a 1-D array as one of its elements: the k-th smallest, k = floor(q (n-1)).

    No interpolation, so the result is an element of `x` whatever the CPU; by partial sort
    (``np.partition``), about 10x faster than ``np.percentile`` on the small arrays of the
    image measures (`vlm.pixels`, `vlm.quality`, the embedded VLM's perception).
    """
    k = int(q * (x.size - 1))
    return float(np.partition(x, k)[k])


def table_cos_sin(angles: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(cos, sin) of a small table of angles (radians) with the C library's scalar functions.

    NumPy's vectorized ``sin``/``cos`` differ by an ulp between SIMD levels; a table read by
    a decision (ray directions, template rotations) must not.
    """
    flat = np.asarray(angles, dtype=np.float64).ravel()
    c = np.fromiter((math.cos(t) for t in flat), np.float64, flat.size)
    s = np.fromiter((math.sin(t) for t in flat), np.float64, flat.size)
    shape = np.shape(angles)
    return c.reshape(shape), s.reshape(shape)


def scalar_atan2(y: NDArray[np.floating], x: NDArray[np.floating]) -> NDArray[np.floating]:
    """Elementwise atan2 (broadcasting) with the C library's scalar function, in the
    operands' dtype.

    NumPy's ``arctan2`` runs Intel's SVML on AVX-512 machines and the C library elsewhere;
    the renderer's pixels (hence every answer) must not depend on which. About 0.9 ms per
    4096 elements.
    """
    yb, xb = np.broadcast_arrays(y, x)
    out = np.fromiter(
        map(math.atan2, yb.ravel().tolist(), xb.ravel().tolist()), np.float64, yb.size
    )
    return out.reshape(yb.shape).astype(np.result_type(y, x))
