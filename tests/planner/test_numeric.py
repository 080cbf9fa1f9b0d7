"""planner.numeric.call: a CasADi function on NumPy arrays through its buffer, bit for bit the
usual call (which converts element by element)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner.numeric import Repeated, call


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


def test_a_repeated_call_reads_its_bound_inputs_and_writes_its_bound_outputs_each_time():
    """A loop that feeds each output back as the next input gives the usual calls' result.
    Rules out a buffer bound once but read stale, or outputs written transposed."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 3)
    f = ca.Function("step", [x, p], [ca.horzcat(x + p[:2], x * p[2])])  # (2, 2)
    step = Repeated(f)
    assert [a.shape for a in step.inputs] == [(1, 2), (1, 3)] and step.outputs[0].shape == (2, 2)
    state, usual = np.array([1.0, -2.0]), np.array([1.0, -2.0])
    for k in range(5):
        params = np.array([0.5 * k, 1.0, 1.0 + 0.1 * k])
        step.inputs[0][0], step.inputs[1][0] = state, params
        step.evaluate()
        out = np.array(f(usual, params))
        assert np.array_equal(step.outputs[0].T, out)
        state, usual = step.outputs[0][1].copy(), out[:, 1]
    with pytest.raises(ValueError, match="sparse"):
        Repeated(ca.Function("d", [ca.SX.sym("y", ca.Sparsity.diag(2))], [ca.SX(1)]))
