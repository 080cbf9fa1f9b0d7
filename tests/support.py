"""Shared helpers of the CLI, output and plot tests: hand-built solutions and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from planner.dynamics import build_model
from planner.results.solution import Knots, Solution, Stats, Status, Trajectory, Verification
from planner.results.trajectory import column_labels

REPO = Path(__file__).resolve().parent.parent

FAST_PROBLEM_TOML = """\
name = "slide"
description = "point mass from 0 to 1 m in 1 s"
[model]
name = "point_mass"
[initial]
q = [0.0]
qd = [0.0]
[final]
q = [1.0]
qd = [0.0]
[horizon]
T = 1.0
[cost]
effort = 1.0
[transcription]
method = "trapezoidal"
N = 20
"""

# A converged answer that fails its verification by construction: a pendulum swing on 6 trapezoidal
# intervals (relative defect 4.7e-2) whose mesh refinement to tol = 1e-3 may take one round only.
UNVERIFIED_PROBLEM_TOML = """\
name = "coarse_swing"
[model]
name = "pendulum"
[initial]
q = [-1.5707963267948966]
qd = [0.0]
[final]
q = [0.0]
qd = [0.0]
[horizon]
T = 1.5
[limits]
tau_max = [10.0]
[cost]
effort = 1.0
[transcription]
method = "trapezoidal"
N = 6
tol = 1e-3
max_rounds = 1
"""

# The built-in pendulum as a URDF (a point mass 1 m out, about -Y, gravity -Z), and a swing of 0.5 rad
# whose problem file names it as robots/pendulum.urdf.
PENDULUM_URDF = """<robot name='pendulum'>
<link name='base'/>
<link name='rod'><inertial><origin xyz='1 0 0'/><mass value='1'/>
 <inertia ixx='0' iyy='0' izz='0' ixy='0' ixz='0' iyz='0'/></inertial></link>
<joint name='swing' type='revolute'><parent link='base'/><child link='rod'/><axis xyz='0 -1 0'/>
 <limit effort='30' velocity='100' lower='-10' upper='10'/><dynamics damping='0.1'/></joint>
</robot>
"""

URDF_PROBLEM_TOML = """name = "swing"
[model]
urdf = "robots/pendulum.urdf"
[initial]
q = [0.0]
qd = [0.0]
[final]
q = [0.5]
qd = [0.0]
[horizon]
T = 1.0
[transcription]
N = 20
[output]
dt = 0.05
"""


MODEL_SPECS = {
    "pendulum": ({"name": "pendulum", "params": {}}, 1, 1),
    "acrobot": ({"name": "acrobot", "params": {}}, 2, 1),
    "arm2": ({"name": "arm2", "params": {"a2": 0.8}}, 2, 2),
    "cartpole": ({"name": "cartpole", "params": {}}, 2, 1),
    "planar_chain": ({"name": "planar_chain", "params": {"masses": [1, 1, 1], "lengths": [1, 0.8, 0.5],
                                                         "coms": [0.5, 0.4, 0.25],
                                                         "inertias": [0.1, 0.1, 0.1]}}, 3, 3),
    "point_mass": ({"name": "point_mass", "params": {}}, 1, 1),
}


def make_solution(model: str = "acrobot", *, T: float = 2.0, N: int = 10, dt: float = 0.02,
                  status: Status = Status.OPTIMAL, tau_max: float = 5.0) -> Solution:
    """A smooth, made-up solution of ``model`` with knots, limits and an embedded spec.

    The motion is a cosine blend from 0 to a fixed configuration; it is not dynamically
    consistent, which the writers and plots do not care about.
    """
    spec_model, nq, nu = MODEL_SPECS[model]
    t = np.linspace(0.0, T, int(round(T / dt)) + 1)
    goal = np.linspace(1.0, 2.0, nq)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    ds = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    dds = 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * t / T)
    q, qd, qdd = np.outer(s, goal), np.outer(ds, goal), np.outer(dds, goal)
    tau = tau_max * 0.8 * np.outer(np.cos(np.pi * t / T), np.ones(nu))
    kt = np.linspace(0.0, T, N + 1)
    idx = np.searchsorted(t, kt).clip(0, len(t) - 1)
    spec = {
        "name": f"{model}_test", "method": "collocation", "model": spec_model,
        "initial": {"q": [0.0] * nq, "qd": [0.0] * nq}, "final": {"q": goal.tolist(), "qd": [0.0] * nq},
        "horizon": {"T": T},
        "limits": {"tau_max": [tau_max] * nu, "q_min": [None] * nq, "q_max": [2.5] + ["free"] * (nq - 1),
                   "qd_max": [3.0] * nq},
        "transcription": {"method": "trapezoidal", "N": N},
    }
    ok = status.ok
    return Solution(
        problem=f"{model}_test", method="collocation", model=model, status=status,
        message="Optimal Solution Found" if ok else "Converged to a point of local infeasibility",
        objective=12.5 if ok else None, final_time=T,
        trajectory=Trajectory(t=t, q=q, qd=qd, qdd=qdd, tau=tau, interpolation="trapezoidal",
                              **column_labels(build_model(spec_model["name"], spec_model["params"]))) if ok else None,
        knots=Knots(t=kt, q=q[idx], qd=qd[idx], qdd=qdd[idx], tau=tau[idx], interval_starts=list(range(N + 1)),
                    scheme="trapezoidal") if ok else None,
        verification=Verification(passed=ok, final_state_error=1e-4, max_state_deviation=2e-4, max_defect=1e-9,
                                  max_limit_violation=0.0, limit_violations={"tau_max": 0.0}, dense_points=400),
        stats=Stats(solver="ipopt", iterations=17, build_time=0.25, solve_time=0.5, total_time=0.8),
        spec=spec,
    )


def check_model_exists(model: str) -> None:
    """Fail early when a helper model is not registered."""
    build_model(MODEL_SPECS[model][0]["name"], MODEL_SPECS[model][0]["params"])


def run_cli(*args: str, cwd: str | Path | None = None, timeout: float = 240,
            env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m collocate ARGS`` (the console script's module) as a user would, from ``cwd``, and capture its output."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(REPO) + os.pathsep + full_env.get("PYTHONPATH", "")
    full_env["COLUMNS"] = "200"  # wide tables whatever the runner set (pytest-xdist workers inherit 80)
    full_env["NO_COLOR"] = "1"
    full_env.pop("COLLOCATE_DEBUG", None)
    if env:
        full_env.update(env)
    return subprocess.run([sys.executable, "-m", "collocate", *args], cwd=cwd or REPO, env=full_env,
                          capture_output=True, text=True, timeout=timeout)
