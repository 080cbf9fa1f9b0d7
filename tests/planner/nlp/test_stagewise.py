"""The stage-wise form of the collocation NLP (planner.nlp.stagewise) and ``solver.name = "fatrop"``.

The lifted NLP is checked against the graph it is lifted from, at random points and without a
solve: the same objective, the same rows, zero gap rows where the copies equal the mesh points,
and the layout fatrop reads (stage sizes adding up, gap rows on the next stage's state alone).
The solves are checked against IPOPT on the same problems: one optimum, verified.
"""

from __future__ import annotations

import copy
import math

import casadi as ca
import numpy as np
import pytest

from planner.errors import ProblemError
from planner.nlp.graph import graph_of
from planner.nlp.key import scheme_of, structure_key
from planner.nlp.stagewise import NotStagewise, analyse, lift
from planner.problem import Problem, bind
from planner.solve import solve

PI = math.pi
PENDULUM = {"name": "sw_pendulum", "model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
            "initial": {"q": [-PI / 2], "qd": [0.0]}, "final": {"q": [PI / 2], "qd": [0.0]},
            "horizon": {"T_min": 1.0, "T_max": 10.0, "T_guess": 5.0}, "limits": {"tau_max": [3.0]},
            "cost": {"effort": 1.0, "time": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 30, "tol": "off"}}
CARTPOLE = {"name": "sw_cartpole", "model": {"name": "cartpole", "params": {"m_cart": 1.0, "m_pole": 0.3, "l": 0.5}},
            "initial": {"q": [0.0, -PI / 2], "qd": [0.0, 0.0]}, "final": {"q": [1.0, PI / 2], "qd": [0.0, 0.0]},
            "horizon": {"T": 2.0}, "limits": {"tau_max": [20.0], "q_min": [-2.0, "free"], "q_max": [2.0, "free"]},
            "cost": {"effort": 1.0}, "transcription": {"method": "hermite_simpson", "N": 30, "tol": "off"}}


def _with(data: dict, **tables) -> dict:
    out = copy.deepcopy(data)
    for table, values in tables.items():
        out.setdefault(table, {}).update(values)
    return out


def _graph(data: dict, mesh: bool = False):
    bound = bind(Problem.model_validate(data))
    scheme = scheme_of(bound)
    key, _ = structure_key(bound, scheme, mesh)
    return graph_of(key, bound.model, scheme, ca.SX)


CASES = {
    "hermite_simpson, free T": (PENDULUM, False),
    "hermite_simpson, fixed T, q limits": (CARTPOLE, False),
    "hermite_simpson compressed": (_with(PENDULUM, transcription={"variant": "compressed"}), False),
    "hermite_simpson explicit, non-uniform mesh": (_with(CARTPOLE, transcription={"dynamics": "explicit"}), True),
    "trapezoidal": (_with(PENDULUM, transcription={"method": "trapezoidal"}), False),
    "radau degree 3, non-uniform mesh": (_with(CARTPOLE, transcription={"method": "radau", "degree": 3}), True),
    "L1 effort (slacks, a nested weight)": (_with(PENDULUM, cost={"effort": 1.0, "effort_l1": 0.5, "time": 1.0}), True),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("fixed_T", [False, True])
def test_the_lifted_nlp_is_the_graph_at_random_points(case, fixed_T):
    data, mesh = CASES[case]
    gr = _graph(data, mesh)
    lf = lift(gr, fixed_T)
    w, p = gr.nlp["x"], gr.nlp["p"]
    graph_fg = ca.Function("graph", [w, p], [gr.nlp["f"], gr.nlp["g"]])
    lifted_fg = ca.Function("lifted", [lf.nlp["x"], lf.nlp["p"]], [lf.nlp["f"], lf.nlp["g"]])
    rng = np.random.default_rng(7)
    n_p = int(p.numel())
    for _ in range(3):
        wv = rng.uniform(-1.0, 1.0, int(w.numel()))
        wv[lf.T_index] = rng.uniform(1.0, 3.0)
        pv = rng.uniform(0.5, 1.5, n_p)
        if mesh:
            N = gr.grid.state_idx.shape[0]
            frac = rng.uniform(0.5, 1.5, N)
            pv[n_p - N:] = frac / frac.sum()
        f, g = (np.asarray(a).ravel() for a in graph_fg(wv, pv))
        ps = np.append(pv, wv[lf.T_index]) if fixed_T else pv
        fl, gl = (np.asarray(a).ravel() for a in lifted_fg(wv[lf.source], ps))
        assert abs(fl - f[0]) <= 1e-10 * max(1.0, abs(f[0]))
        own = lf.rows >= 0
        assert np.max(np.abs(gl[own] - g[lf.rows[own]])) <= 1e-10 * max(1.0, np.max(np.abs(g)))
        assert np.max(np.abs(gl[~own])) == 0.0  # copies equal to the mesh points close every gap
        assert sorted(lf.rows[own].tolist()) == list(range(len(g)))  # every graph row once


@pytest.mark.parametrize("fixed_T", [False, True])
def test_the_lifted_layout_is_the_one_fatrop_reads(fixed_T):
    gr = _graph(PENDULUM)
    lf = lift(gr, fixed_T)
    st = lf.structure
    N, nx, nu, ng = st["N"], st["nx"], st["nu"], st["ng"]
    assert N == 30 and len(nx) == len(nu) == len(ng) == N + 1
    assert sum(nx) + sum(nu) == int(lf.nlp["x"].numel())
    assert sum(nx[1:]) + sum(ng) == int(lf.nlp["g"].numel())
    homed = lf.home[lf.home >= 0]
    assert len(set(homed.tolist())) == len(homed)  # one original per graph variable
    assert (lf.home[lf.T_index] < 0) == fixed_T
    # stage k's rows reach only stage k's state and controls, and its gap rows x_{k+1} with +I
    jac = ca.Function("j", [lf.nlp["x"], lf.nlp["p"]], [ca.jacobian(lf.nlp["g"], lf.nlp["x"])])
    J = np.asarray(jac(np.random.default_rng(1).uniform(0.5, 1.5, int(lf.nlp["x"].numel())),
                       np.ones(int(lf.nlp["p"].numel()))))
    col, row = 0, 0
    for k in range(N + 1):
        width = nx[k] + nu[k]
        if k < N:
            gap = J[row:row + nx[k + 1]]
            assert np.array_equal(gap[:, col + width:col + width + nx[k + 1]], np.eye(nx[k + 1]))
            assert not np.any(gap[:, :col]) and not np.any(gap[:, col + width + nx[k + 1]:])
            row += nx[k + 1]
        path = J[row:row + ng[k]]
        assert not np.any(path[:, :col]) and not np.any(path[:, col + width:])
        row += ng[k]
        col += width


def test_jerk_rows_via_points_and_l1_slacks_are_stage_wise():
    from planner.problem import load_problem
    from tests.support import REPO
    for data in (load_problem(REPO / "problems" / "arm2_jerk_waypoints.toml").model_dump(mode="json", exclude_none=True),
                 _with(PENDULUM, cost={"effort_l1": 1.0})):
        an = analyse(_graph(data))
        assert an.row_stage.max() == 30 and len(an.terms) > 30


def test_summands_split_sums_differences_negations_and_weights():
    """The additive terms of a hand-made objective sum to it at random points, each of them within
    one point's variables, and a constant term is kept (a zero one dropped)."""
    from planner.nlp.stagewise import _summands
    w = ca.SX.sym("w", 6)
    T, p = ca.SX.sym("T"), ca.SX.sym("p")
    parts = [w[0] ** 2, w[1] * w[2], ca.sin(w[3]), w[4], w[5] ** 3]
    expr = p * ((T / 3) * (parts[0] - parts[1] + 2 * parts[2])) - (-(parts[3])) - parts[4] / T + 7.0 + 0.0
    terms = _summands(expr, w)
    f = ca.Function("f", [w, T, p], [expr, ca.vertcat(*terms)])
    rng = np.random.default_rng(3)
    for _ in range(3):
        whole, each = (np.asarray(a).ravel() for a in f(rng.uniform(-1, 1, 6), rng.uniform(1, 2), rng.uniform(1, 2)))
        assert abs(each.sum() - whole[0]) <= 1e-12 * max(1.0, abs(whole[0]))
    sp = ca.jacobian_sparsity(ca.vertcat(*terms), w)
    touched = [set() for _ in terms]
    for r, c in zip(*sp.get_triplet()):
        touched[r].add(c)
    assert sorted(len(s) for s in touched if s) == [1, 1, 1, 1, 2]  # w1 w2 share one product
    assert sum(1 for s in touched if not s) == 1  # the constant 7


def test_fatrops_flags_read_as_ipopts_statuses():
    from planner.nlp.stagewise import fatrop_status
    assert [fatrop_status(f) for f in (0, 1, 4)] == ["Solve_Succeeded", "Maximum_Iterations_Exceeded",
                                                      "Infeasible_Problem_Detected"]
    assert fatrop_status(7) == "fatrop return flag 7"


def test_a_row_or_a_summand_across_mesh_points_is_refused():
    gr = _graph(PENDULUM)
    X = gr.X
    two = copy.copy(gr)  # the midpoints of intervals 0 and 1: two intervals, one mesh point between
    two.nlp = dict(gr.nlp, g=ca.vertcat(gr.nlp["g"], X[0, 1] - X[0, 3]))
    with pytest.raises(NotStagewise, match="from grid point 1 to 3"):
        analyse(two)
    periodic = copy.copy(gr)
    periodic.nlp = dict(gr.nlp, g=ca.vertcat(gr.nlp["g"], X[1, 0] - X[1, -1]))
    with pytest.raises(NotStagewise, match="constraint row .* across a mesh point"):
        analyse(periodic)
    coupled = copy.copy(gr)
    coupled.nlp = dict(gr.nlp, f=gr.nlp["f"] + X[0, 0] * X[0, -1])
    with pytest.raises(NotStagewise, match="objective term .* across a mesh point"):
        analyse(coupled)


def test_a_problem_that_is_not_stage_wise_is_a_solver_name_error(monkeypatch):
    from planner.nlp import stagewise

    def coupled(gr):
        raise NotStagewise("constraint row 7 reaches from grid point 0 to 60, across a mesh point")

    monkeypatch.setattr(stagewise, "analyse", coupled)
    with pytest.raises(ProblemError) as err:
        solve(_with(PENDULUM, solver={"name": "fatrop"}, transcription={"N": 29}))  # a structure not built yet
    assert err.value.field == "solver.name" and "ipopt" in err.value.reason and "grid point 0 to 60" in err.value.reason


@pytest.mark.parametrize("data", [PENDULUM, CARTPOLE], ids=["free T", "fixed T"])
def test_fatrop_finds_ipopts_optimum_and_verdict(data):
    ref = solve(data)
    sol = solve(_with(data, solver={"name": "fatrop"}))
    assert ref.ok and sol.ok and sol.stats.solver == "fatrop"
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))
    assert sol.verification.passed == ref.verification.passed  # the same answer: the same verdict
    assert sol.verification.max_relative_defect == pytest.approx(ref.verification.max_relative_defect, rel=1e-3)
    assert np.max(np.abs(sol.trajectory.q - ref.trajectory.q)) < 1e-4
    # fatrop's answer is feasible for the graph itself, not only for the lifted NLP (the copies
    # equal the mesh points they stand for)
    from planner.collocation.setup import make_setup
    setup = make_setup(bind(Problem.model_validate(_with(data, solver={"name": "fatrop"}))))  # the solver used
    gr = _graph(data)
    g_fn = ca.Function("g", [gr.nlp["x"], gr.nlp["p"]], [gr.nlp["g"]])
    g = np.asarray(g_fn(np.asarray(sol.multipliers.x), setup.params_with(setup.weights))).ravel()
    assert np.all(g >= setup.lbg - 1e-6) and np.all(g <= setup.ubg + 1e-6)
    # a fixed final time is a parameter, not a state: stage 0's state is one variable shorter
    fixed = data["horizon"].get("T") is not None
    assert setup.nlp.solver.stats()["nx"][0] == lift(gr, False).structure["nx"][0] - (1 if fixed else 0)
    # the graph's multipliers (the refinement's error estimate and warm starts read them), a fixed
    # final time's from fatrop's parameter multiplier
    for name in ("lam_g", "lam_x"):
        a, b = (np.asarray(getattr(s.multipliers, name)) for s in (ref, sol))
        assert np.max(np.abs(a - b)) <= 1e-5 * np.max(np.abs(a)), name


def test_fatrop_refines_to_the_same_verified_answer():
    data = _with(PENDULUM, transcription={"tol": 1e-3, "N": 20})
    ref = solve(data)
    sol = solve(_with(data, solver={"name": "fatrop"}))
    assert sol.ok and sol.verification.passed and len(sol.stats.rounds) == len(ref.stats.rounds) > 1
    assert [r.intervals for r in sol.stats.rounds] == [r.intervals for r in ref.stats.rounds]
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))


def test_fatrops_iteration_cap_is_a_max_iterations_answer():
    sol = solve(_with(PENDULUM, solver={"name": "fatrop", "max_iter": 3}, transcription={"coarse_start": "off"}))
    assert not sol.ok and sol.status.value == "max_iterations", sol.message


def test_an_infeasible_problem_is_an_infeasible_answer_from_fatrop():
    data = {"name": "sw_infeasible", "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
            "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T": 0.1}, "limits": {"tau_max": [1e-3]},
            "cost": {"effort": 1.0}, "solver": {"name": "fatrop"},
            "transcription": {"method": "trapezoidal", "N": 10, "tol": "off"}}
    sol = solve(data)
    assert sol.status.value == "infeasible" and "infeasible" in sol.message, sol.message
