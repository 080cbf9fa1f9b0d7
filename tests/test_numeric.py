"""planner.numeric.call: a CasADi function on NumPy arrays through its buffer, bit for bit the
usual call (which converts element by element)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner.numeric import call


def _function() -> ca.Function:
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y", 3)
    return ca.Function("g", [x, y], [ca.vertcat(ca.sin(x[0]) * y[1], x[1] * y[2] + y[0], x[0]), ca.sumsqr(x) * y.T])


@pytest.mark.parametrize("order", ["C", "F"])
def test_a_mapped_call_equals_the_usual_call_in_every_output_and_memory_order(order):
    """Rules out reading the inputs or writing the outputs in the wrong (row-major) order, which
    a square or single-column test could not see."""
    m = _function().map(7)
    rng = np.random.default_rng(0)
    a, b = np.asarray(rng.normal(size=(2, 7)), order=order), np.asarray(rng.normal(size=(3, 7)), order=order)
    usual = [np.array(o) for o in m(a, b)]
    fast = call(m, a, b)
    assert [o.shape for o in fast] == [(3, 7), (1, 21)]
    for u, f in zip(usual, fast):
        assert np.array_equal(u, f)


def test_a_single_column_is_repeated_over_a_maps_columns_as_casadi_does():
    m = _function().map(5)
    a = np.arange(10.0).reshape(2, 5)
    p = np.array([1.0, 2.0, 3.0])
    usual = [np.array(o) for o in m(a, p)]
    for u, f in zip(usual, call(m, a, p)):
        assert np.array_equal(u, f)


def test_a_wrong_shape_or_count_is_a_value_error_naming_the_shapes():
    m = _function().map(5)
    with pytest.raises(ValueError, match=r"\(2, 5\)"):
        call(m, np.zeros((2, 4)), np.zeros(3))
    with pytest.raises(ValueError, match="2 inputs"):
        call(m, np.zeros((2, 5)))


def test_a_function_with_sparse_inputs_takes_the_usual_call():
    x = ca.SX.sym("x", ca.Sparsity.diag(3))
    f = ca.Function("d", [x], [ca.sum1(x)])
    (out,) = call(f, np.diag([1.0, 2.0, 3.0]))
    assert np.array_equal(out, np.array([[1.0, 2.0, 3.0]]))
