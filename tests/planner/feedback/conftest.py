"""The swing-ups the feedback tests share, each solved once per test process."""

import pytest

import planner
from tests.planner.feedback.support import acrobot_problem, cartpole_problem


@pytest.fixture(scope="session")
def acrobot():
    """``(problem, solution)``: the acrobot swing-up with gains, checked with a 5 % heavier second link too."""
    problem = acrobot_problem(mismatch={"m2": 1.05})
    return problem, planner.solve(problem)


@pytest.fixture(scope="session")
def cartpole():
    """``(problem, solution)``: the cart-pole swing-up with gains, checked with a 5 % heavier pole too."""
    problem = cartpole_problem(mismatch={"m_pole": 1.05})
    return problem, planner.solve(problem)
