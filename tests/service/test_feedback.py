"""The service accepts ``[feedback]`` and returns the gains and their closed loop (a loopback
``python -m service serve`` subprocess of two workers)."""

from __future__ import annotations

import signal

import numpy as np
import pytest

import planner
from service.client import PlannerClient
from tests.service.instances import ServiceProcess, from_file

pytestmark = pytest.mark.timeout(300)


def test_the_service_returns_the_gains_of_a_feedback_problem_fanned_out_over_its_starts():
    """``solver.starts = 2`` fans the starts out to both workers; the gather attaches the gains and
    checks the closed loop, as a local solve does; the binary reply carries them."""
    problem = from_file("cartpole_swingup", "cartpole_feedback", method="hermite_simpson", N=60, tol="off")
    problem["solver"] = {**problem.get("solver", {}), "starts": 2}
    problem["feedback"] = {"starts": "positions", "mismatch": {"m_pole": 1.05}}
    local = planner.solve(problem)
    svc = ServiceProcess("svc-feedback", workers=2).wait_ready()
    try:
        client = PlannerClient(svc.endpoint)
        try:
            assert client.wait_for_instances(1, 10) == ["svc-feedback"]
            sol = client.plan(problem, timeout=240, encoding="binary")
        finally:
            client.close()
    finally:
        assert svc.stop(signal.SIGINT) == 0, svc.log()
    assert sol.ok and sol.gains is not None, sol.message
    assert np.asarray(sol.gains.K).shape == (len(sol.trajectory.t), 1, 4)
    cl = sol.verification.closed_loop
    assert cl is not None and cl.passed and sol.verification.passed
    assert [r.label for r in cl.runs] == [r.label for r in local.verification.closed_loop.runs]
    assert sol.final_time == local.final_time
    np.testing.assert_allclose(sol.gain(np.linspace(0, 2, 9)), local.gain(np.linspace(0, 2, 9)),
                               rtol=1e-6, atol=1e-6 * np.max(np.abs(np.asarray(local.gains.K))))
