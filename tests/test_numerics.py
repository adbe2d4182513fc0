"""`vlmsearch.numerics`: fixed-order sums, quantized comparisons, scalar trigonometry."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vlmsearch.numerics import (
    SCORE_BITS,
    argmax_first,
    argsort_desc,
    fdot,
    order_quantile,
    quantize,
    scalar_atan2,
    table_cos_sin,
)

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@given(arrays(np.float64, st.integers(1, 200), elements=finite), st.data())
def test_argmax_first_is_the_first_index_of_the_largest_quantized_score(
    score: np.ndarray, data: st.DataObject
) -> None:
    feasible = data.draw(arrays(np.bool_, score.shape))
    q = np.where(feasible, quantize(score), -np.inf)
    assert argmax_first(score, feasible) == int(np.argmax(q))
    assert argmax_first(score) == int(np.argmax(quantize(score)))


def test_scores_equal_up_to_the_last_bits_tie_to_the_lowest_index() -> None:
    a = 0.1 + 0.2 + 0.3  # 0.6000000000000001
    b = 0.3 + 0.2 + 0.1  # 0.6 : the same sum in another order
    assert a != b
    assert argmax_first([b, a]) == 0 and argmax_first([a, b]) == 0
    # a real difference of a few quanta still decides
    step = 4.0 / 2**SCORE_BITS
    assert argmax_first([1.0, 1.0 + step]) == 1
    assert argmax_first([1.0, 2.0, 3.0], [True, True, False]) == 1
    assert argmax_first([-np.inf, -np.inf]) == 0  # nothing feasible: the first, as np.argmax


def test_argsort_desc_orders_by_quantized_score_then_index() -> None:
    tiny = 1e-12
    order = argsort_desc([0.5, 0.9, 0.9 + tiny, 0.1, 0.5 - tiny])
    assert order.tolist() == [1, 2, 0, 4, 3]


@given(
    arrays(np.float64, (5, 7), elements=finite),
    arrays(np.float64, (7,), elements=finite),
)
def test_fdot_is_a_dot_product(a: np.ndarray, b: np.ndarray) -> None:
    assert np.allclose(fdot(a, b), a @ b, rtol=1e-12, atol=1e-9)
    # the same bytes whatever the memory layout of an equal operand
    assert fdot(np.asfortranarray(a), b).tobytes() == fdot(a, b).tobytes()


def test_table_trigonometry_is_the_c_library() -> None:
    t = np.linspace(-7.0, 7.0, 97)
    c, s = table_cos_sin(t)
    assert c.tolist() == [math.cos(x) for x in t]
    assert s.tolist() == [math.sin(x) for x in t]
    y = np.linspace(-3, 3, 12, dtype=np.float32).reshape(3, 4)
    x = np.float32(-1.5)
    got = scalar_atan2(y, np.full_like(y, x))
    assert got.dtype == np.float32
    assert np.allclose(got, np.arctan2(y, x), atol=1e-6)
    assert scalar_atan2(y, np.full_like(y, x)).tobytes() == got.tobytes()


@given(
    arrays(np.float32, st.integers(1, 300), elements=st.floats(-1e3, 1e3, width=32)),
    st.floats(0.0, 1.0),
)
def test_order_quantile_is_the_lower_order_statistic(x: np.ndarray, q: float) -> None:
    # an element of x (no interpolation): the floor(q (n - 1))-th smallest; x is not reordered
    before = x.copy()
    assert order_quantile(x, q) == float(np.sort(x)[int(q * (x.size - 1))])
    assert np.array_equal(x, before)
