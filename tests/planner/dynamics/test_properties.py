"""Property-based checks of the Newton–Euler recursion on random chains (hypothesis)."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.dynamics import build_model
from planner.dynamics.models import MIN_JOINT_INERTIA
from planner.errors import ModelError

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def chains(draw):
    n = draw(st.integers(min_value=1, max_value=4))
    vec = lambda lo, hi: draw(st.lists(st.floats(lo, hi, **finite), min_size=n, max_size=n))
    params = {"masses": vec(0.05, 5.0), "lengths": vec(0.1, 2.0), "coms": vec(-1.0, 1.0),
              "inertias": vec(0.0, 1.0), "damping": vec(0.0, 0.5), "g": draw(st.floats(0.0, 20.0, **finite))}
    state = [draw(st.lists(st.floats(-5.0, 5.0, **finite), min_size=n, max_size=n)) for _ in range(3)]
    return params, state


def _pin(params):
    model = pin.Model()
    parent = 0
    n = len(params["masses"])
    for i in range(n):
        origin = np.zeros(3) if i == 0 else np.array([params["lengths"][i - 1], 0.0, 0.0])
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), origin), f"j{i}")
        model.appendBodyToJoint(jid, pin.Inertia(params["masses"][i], np.array([params["coms"][i], 0.0, 0.0]),
                                                 np.diag([0.0, 0.0, params["inertias"][i]])), pin.SE3.Identity())
        parent = jid
    model.gravity.linear = np.array([0.0, -params["g"], 0.0])
    return model


@settings(max_examples=60, deadline=None)
@given(chains())
def test_random_chains_match_pin_and_have_a_valid_mass_matrix(case):
    params, (q, qd, qdd) = case
    last = params["inertias"][-1] + params["masses"][-1] * params["coms"][-1] ** 2
    if last < MIN_JOINT_INERTIA:  # a degenerate last link is refused, naming the field
        with pytest.raises(ModelError) as err:
            build_model("planar_chain", params)
        assert err.value.field == f"model.params.inertias[{len(params['masses']) - 1}]"
        return
    model = build_model("planar_chain", params)
    q, qd, qdd = (np.array(v) for v in (q, qd, qdd))
    pm = _pin(params)
    expected = pin.rnea(pm, pm.createData(), q, qd, qdd) + np.array(params["damping"]) * qd
    tau = model.inverse_dynamics(q, qd, qdd)
    assert np.max(np.abs(tau - expected)) <= 1e-10 * max(1.0, np.max(np.abs(expected)))
    M = model.mass_matrix(q)
    assert np.allclose(M, M.T, atol=1e-12)
    if min(params["inertias"]) < 1e-3:
        # point-mass links can make M singular in particular configurations (collinear links);
        # with rotational inertia on every link, sum I_i a_i a_i^T (triangular a_i) bounds M below
        return
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # forward dynamics inverts inverse dynamics (every joint actuated by default)
    back = model.forward_dynamics(q, qd, tau)
    assert np.max(np.abs(back - qdd)) <= 1e-7 * max(1.0, np.max(np.abs(qdd))) * max(1.0, np.linalg.cond(M))
