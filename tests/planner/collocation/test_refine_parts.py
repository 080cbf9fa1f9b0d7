"""The refinement's parts on hand-made answers: no solve, each against a closed form.

- the conservative limits' part of the objective estimate (``estimate.limit_error``): Bernstein
  coefficients placed on a limit whose polynomial's true extreme is known;
- the dynamics part of a first-order (ODE) model (``estimate.dynamics_error``): a harmonic
  oscillator's exact flow against a constant state polynomial;
- switches of two efforts at one instant merged into one bracket (``events.switch_brackets``);
- exactly ``MAX_JUNCTIONS`` junctions kept, one more left to the estimates (``events.junction_brackets``);
- a round's multipliers moved onto another mesh (``transfer.transferred_duals``): linear densities
  and costates, which the linear interpolation carries exactly;
- a continuous effort's ramp on the next mesh (``mesh.next_mesh``): its four points, the
  equidistributed points that make way for them, and the interval count they fit in.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from planner.collocation.estimate import dynamics_error, junctions, limit_error
from planner.collocation.events import MAX_JUNCTIONS, junction_brackets, switch_brackets
from planner.collocation.mesh import SAFETY, SWITCH_SHRINK, next_mesh
from planner.collocation.transfer import transferred_duals
from planner.nlp import obtain
from planner.problem import bind, parse_problem
from planner.results.piecewise import PiecewisePolynomial
from planner.results.trajectory import CollocationTrajectory
from planner.solve import solve
from planner.verify import dense_grid, verify


def _point_mass(N: int, method: str = "hermite_simpson", T: float = 3.0, **limits):
    data = dict(name="parts", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": ["free"], "qd": ["free"]}, horizon={"T": T}, cost={"effort": 1.0},
                limits=limits, transcription={"method": method, "N": N, "tol": "off"})
    return bind(parse_problem(data))


def _trajectory(breaks, q, tau, qd=None, second_order=True) -> CollocationTrajectory:
    """Local-time monomial coefficients (N, degree + 1, n) as a collocation trajectory."""
    breaks = np.asarray(breaks, dtype=float)
    q_poly = PiecewisePolynomial(breaks, np.asarray(q, dtype=float))
    qd_poly = PiecewisePolynomial(breaks, np.asarray(qd if qd is not None else np.zeros_like(q), dtype=float))
    return CollocationTrajectory(final_time=float(breaks[-1]), breakpoints=breaks, interpolation="test",
                                 q_poly=q_poly, qd_poly=qd_poly, tau_poly=PiecewisePolynomial(breaks, np.asarray(tau, dtype=float)),
                                 second_order=second_order)


TOL = 1e-3


def _defect_for_ratio(ratio, N=20, rate=2):
    """Defects on N intervals that each ask for h / ratio: ``SAFETY TOL ratio^rate``."""
    return np.full(N, SAFETY * TOL * ratio ** rate)


def _multipliers(**vectors):
    return SimpleNamespace(multipliers=SimpleNamespace(**vectors))


# --- the conservative limits' cost ----------------------------------------------------------------

@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_conservative_limits_cost_is_its_multiplier_times_the_room_to_the_true_extreme(side):
    """Hermite–Simpson on 3 intervals of 1 s, |u| <= 2, |q| <= 0.5.  Interval 0's effort
    u = 4 s (1 - s) has Bernstein coefficients (0, 2, 0): its middle one is on the limit while its
    true maximum is 1 (at s = 1/2), room 1.  Interval 1's state q = 1.5 s (1 - s) is the cubic of
    Bernstein coefficients (0, 0.5, 0.5, 0): both between-point rows are on the limit, its true
    maximum 0.375, room 0.125 each.  With multipliers 0.3 on the effort's rows and 0.7 on the
    state's, the cost is [0.3 * 1, 2 * 0.7 * 0.125, 0]; mirrored (lower limits, negative
    multipliers) the same."""
    bound = _point_mass(3, tau_max=[2.0], q_min=[-0.5], q_max=[0.5])
    nlp, _ = obtain(bound)
    tau = np.zeros((3, 3, 1))
    tau[0, :, 0] = side * np.array([0.0, 4.0, -4.0])
    q = np.zeros((3, 4, 1))
    q[1, :, 0] = side * np.array([0.0, 1.5, -1.5, 0.0])
    fn = _trajectory([0.0, 1.0, 2.0, 3.0], q, tau)
    lam = np.zeros(nlp.n_g)
    lam[nlp.g_blocks["tau_between"]] = side * 0.3
    lam[nlp.g_blocks["state_between"]] = side * 0.7
    got = limit_error(bound, nlp, _multipliers(lam_g=lam), fn)
    assert got == pytest.approx([0.3, 2 * 0.7 * 0.125, 0.0], abs=1e-15)


def test_a_limit_off_its_bound_or_without_multipliers_costs_nothing():
    """The same polynomials 0.1 below every limit: no row is active, nothing is wasted; and a
    solution without multipliers has no estimate."""
    bound = _point_mass(3, tau_max=[2.1], q_min=[-0.6], q_max=[0.6])
    nlp, _ = obtain(bound)
    tau = np.zeros((3, 3, 1))
    tau[0, :, 0] = [0.0, 4.0, -4.0]
    q = np.zeros((3, 4, 1))
    q[1, :, 0] = [0.0, 1.5, -1.5, 0.0]
    fn = _trajectory([0.0, 1.0, 2.0, 3.0], q, tau)
    assert limit_error(bound, nlp, _multipliers(lam_g=np.ones(nlp.n_g)), fn) == pytest.approx(np.zeros(3), abs=0)
    assert limit_error(bound, nlp, SimpleNamespace(multipliers=None), fn) == pytest.approx(np.zeros(3), abs=0)


# --- the dynamics estimate of a first-order model ---------------------------------------------------

def test_a_first_order_models_dynamics_estimate_prices_its_exact_flows_gap():
    """Van der Pol with mu = 0 is the harmonic oscillator x1' = x2, x2' = -x1 + u.  With u = 0 and
    the state held at (1, 0) on each of two intervals of h = 0.5 s, the exact flow ends at
    (cos h, -sin h): the gap e = (cos h - 1, -sin h), priced by the end rows' multipliers (a, b):
    -(a e1 + b e2) per interval.  The integration is verification's local simulation (the
    answer's own ``verify``); without one (an unconverged answer) the estimate is zero."""
    data = dict(name="ode", model={"name": "vanderpol", "params": {"mu": 0.0}}, initial={"q": [1.0, 0.0]},
                final={"q": ["free", "free"]}, horizon={"T": 1.0}, cost={"effort": 1.0},
                transcription={"method": "trapezoidal", "N": 2, "tol": "off"})
    bound = bind(parse_problem(data))
    nlp, _ = obtain(bound)
    h, a, b = 0.5, 0.8, -1.3
    x = np.zeros((2, 2, 2))
    x[:, 0, 0] = 1.0  # x1 = 1, x2 = 0 on both intervals (a constant: its derivative polynomial is zero)
    fn = _trajectory([0.0, h, 2 * h], x, np.zeros((2, 2, 1)), qd=np.zeros((2, 2, 2)), second_order=False)
    sl = nlp.g_blocks["defects"]
    lam = np.zeros(nlp.n_g)
    lam[sl] = np.tile([a, b], (sl.stop - sl.start) // 2)  # (rows, N, nx), the state components fastest
    e1, e2 = math.cos(h) - 1.0, -math.sin(h)
    answer = SimpleNamespace(multipliers=SimpleNamespace(lam_g=lam), verification=verify(bound, fn))
    got = dynamics_error(bound, nlp, answer, fn)
    assert got == pytest.approx([-(a * e1 + b * e2)] * 2, rel=1e-7)
    unsimulated = SimpleNamespace(multipliers=answer.multipliers, verification=verify(bound, fn, simulate=False))
    assert not dynamics_error(bound, nlp, unsimulated, fn).any()


# --- switches at one instant --------------------------------------------------------------------------

def test_two_efforts_switching_at_one_instant_are_one_bracket_from_the_earliest_start_to_the_latest_end():
    """Efforts on [-1, 1] over 4 intervals of 1 s: u0 jumps from +1 to -1 at the mesh point t = 2
    (bracket (2, 2, 2)); u1 ramps linearly from +1 at t = 1 to -1 at t = 3, crossing mid-range at
    t = 2, at +1 within 1 % of the range (0.02) up to t = 1.02, at -1 from t = 2.98.  One bracket:
    time 2, from the last dense point <= 1.02 to the first >= 2.98."""
    breaks = np.arange(5.0)
    tau = np.zeros((4, 2, 2))
    tau[:, 0, 0] = [1.0, 1.0, -1.0, -1.0]
    tau[1, :, 1], tau[2, :, 1] = [1.0, -1.0], [0.0, -1.0]
    tau[0, 0, 1], tau[3, 0, 1] = 1.0, -1.0
    fn = _trajectory(breaks, np.zeros((4, 2, 2)), tau)
    bound = SimpleNamespace(tau_min=np.array([-1.0, -1.0]), tau_max=np.array([1.0, 1.0]))
    t = dense_grid(fn)
    start, end = t[t <= 1.02 + 1e-12].max(), t[t >= 2.98 - 1e-12].min()
    got = switch_brackets(bound, fn)
    assert len(got) == 1
    assert got[0] == pytest.approx((2.0, start, end), abs=1e-12)
    # each alone: its own bracket
    for a, want in ((0, (2.0, 2.0, 2.0)), (1, (2.0, start, end))):
        one = _trajectory(breaks, np.zeros((4, 2, 1)), tau[:, :, a:a + 1])
        alone = switch_brackets(SimpleNamespace(tau_min=np.array([-1.0]), tau_max=np.array([1.0])), one)
        assert len(alone) == 1 and alone[0] == pytest.approx(want, abs=1e-12)


# --- as many junctions as MAX_JUNCTIONS ---------------------------------------------------------------

@pytest.mark.parametrize("touches", [MAX_JUNCTIONS, MAX_JUNCTIONS + 1])
def test_max_junctions_junctions_are_kept_and_one_more_is_left_to_the_estimates(touches):
    """The trapezoid on N = 45 uniform intervals, u <= 1: an effort that touches its limit at the
    grid points 2, 5, 8, ... (alone each time) has one junction bracket (t_{i-1}, t_{i+1}) per
    touch (fractions of T).  ``MAX_JUNCTIONS`` of them are junctions; one more is a chattering arc:
    none, and a note."""
    N = 45
    bound = _point_mass(N, method="trapezoidal", tau_max=[1.0])
    nlp, _ = obtain(bound)
    u = np.zeros((1, N + 1))
    points = [2 + 3 * k for k in range(touches)]
    u[0, points] = 1.0
    sol = _multipliers(x=nlp.layout.pack(U=u))
    br = np.linspace(0.0, 1.0, N + 1)
    found, note = junction_brackets(bound, sol, br, [], 0.0, False)
    if touches <= MAX_JUNCTIONS:
        assert note is None
        assert np.array(found) == pytest.approx(np.array([((i - 1) / N, (i + 1) / N) for i in points]), abs=1e-12)
    else:
        assert found == [] and f"{touches} limit-arc junctions" in note


# --- multipliers moved onto a new mesh ----------------------------------------------------------------

def test_a_rounds_multipliers_move_as_densities_times_the_new_local_length_and_costates_as_they_are():
    """Hermite–Simpson, |u| <= 1, from 2 uniform intervals (h = 1/2 of T) to the mesh of fractions
    (0.1, 0.2, 0.3, 0.4).  Multipliers made from linear densities, rho(t) = 1 + 2 t (fractions of
    T) times the old local length 1/2, become rho(t) times the new local length: an interval's
    own length inside it, the mean of the two at an interior mesh point.  The continuity rows'
    costates c(t) = (3 - t, 0.5 + 4 t) at each interval's midpoint and end are carried as they are;
    an interval block's densities (rho at the interval's midpoint) times the new lengths; both held
    at the old rows' first and last times outside them (a new midpoint before the old first one);
    the final time's multiplier is copied."""
    old_bound, new_bound = _point_mass(2, tau_min=[-1.0], tau_max=[1.0]), _point_mass(4, tau_min=[-1.0], tau_max=[1.0])
    old_nlp, _ = obtain(old_bound, mesh=True)
    new_nlp, _ = obtain(new_bound, mesh=True)

    def rho(t):
        return 1.0 + 2.0 * t

    old_pts = np.linspace(0.0, 1.0, 5)  # the grid points of 2 Hermite-Simpson intervals: ends and midpoints
    lam_x = old_nlp.layout.pack(X=np.vstack([rho(old_pts), -rho(old_pts)]) * 0.5, U=rho(old_pts)[None] * 0.5,
                                T=np.array([[0.25]]))
    lam_g = np.zeros(old_nlp.n_g)
    lam_g[old_nlp.g_blocks["dynamics"]] = rho(old_pts) * 0.5
    # defects (rows at the interval's midpoint and end, intervals, components)
    s_old = np.array([[0.25, 0.5], [0.75, 1.0]]).T  # (rows, intervals) times
    lam_g[old_nlp.g_blocks["defects"]] = np.stack([3.0 - s_old, 0.5 + 4.0 * s_old], axis=-1).ravel()
    lam_g[old_nlp.g_blocks["tau_between"]] = rho(np.array([0.25, 0.75])) * 0.5

    fr = np.array([0.1, 0.2, 0.3, 0.4])
    got_x, got_g = transferred_duals(old_nlp, _multipliers(lam_x=lam_x, lam_g=lam_g), np.array([0.5, 0.5]),
                                     SimpleNamespace(nlp=new_nlp, bound=new_bound, mesh=fr))

    br = np.concatenate([[0.0], np.cumsum(fr)])
    mids = 0.5 * (br[:-1] + br[1:])
    pts = np.array([0.0, mids[0], br[1], mids[1], br[2], mids[2], br[3], mids[3], 1.0])
    length = np.array([0.1, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.4])  # the mean of the two at 0.1, 0.3, 0.6
    want_x = new_nlp.layout.pack(X=np.vstack([rho(pts), -rho(pts)]) * length, U=rho(pts)[None] * length,
                                 T=np.array([[0.25]]))
    assert got_x == pytest.approx(want_x, rel=1e-12, abs=1e-15)
    g = new_nlp.g_blocks
    assert got_g[g["dynamics"]] == pytest.approx(rho(pts) * length, rel=1e-12)
    # (rows, intervals) times, held at the old rows' first and last times outside them
    s_new = np.stack([np.clip(mids, 0.25, 0.75), np.clip(br[1:], 0.5, 1.0)])
    assert got_g[g["defects"]] == pytest.approx(np.stack([3.0 - s_new, 0.5 + 4.0 * s_new], axis=-1).ravel(), rel=1e-12)
    assert got_g[g["tau_between"]] == pytest.approx(rho(np.clip(mids, 0.25, 0.75)) * fr, rel=1e-12)


def test_multipliers_of_another_structure_are_not_moved():
    """A solution whose vectors do not fit the old NLP lends no multipliers."""
    bound = _point_mass(2, tau_min=[-1.0], tau_max=[1.0])
    nlp, _ = obtain(bound, mesh=True)
    bad = _multipliers(lam_x=np.zeros(nlp.layout.size + 1), lam_g=np.zeros(nlp.n_g))
    assert transferred_duals(nlp, bad, np.array([0.5, 0.5]), SimpleNamespace(nlp=nlp, bound=bound, mesh=None)) is None
    assert transferred_duals(nlp, SimpleNamespace(multipliers=None), np.array([0.5, 0.5]),
                             SimpleNamespace(nlp=nlp, bound=bound, mesh=None)) is None


# --- a continuous effort's ramp -----------------------------------------------------------------------

def test_a_ramp_pins_its_ends_and_brackets_its_estimate_and_its_four_points_fit_in_n():
    """N = 20 uniform intervals each asking for h / 0.78 (a need of 15.6: 16 intervals) and a ramp
    from a = 0.32 to b = 0.52 estimated at s = 0.42 (fractions of T): its four points a, s - eps,
    s + eps, b (eps = (b - a) / (2 SWITCH_SHRINK) = 0.01) fit in N = 16 + 4, so N stays.  The
    equidistributed points of the uniform need are j / n; those in the estimate's bracket
    (s - 3 eps, s + 3 eps) and those within a quarter spacing of a pinned end make way, and no
    other: for n = 18, 8/18 (0.444) and 6/18 (0.333, 0.013 from a) go, 7/18 (0.389, 0.031 below
    s) stays, which gives the 20 intervals."""
    br = np.linspace(0.0, 1.0, 21)
    d = _defect_for_ratio(0.78)
    s, a, b = 0.42, 0.32, 0.52
    eps = (b - a) / (2 * SWITCH_SHRINK)
    frac = next_mesh(br, d, TOL, 2, N0=20, ramps=[(s, a, b)])
    knots = np.concatenate([[0.0], np.cumsum(frac)])
    uniform = np.arange(19) / 18
    kept = uniform[(uniform != 8 / 18) & (uniform != 6 / 18)]
    assert eps == pytest.approx(0.01)
    assert len(frac) == 20
    assert knots == pytest.approx(np.sort(np.concatenate([kept, [a, s - eps, s + eps, b]])), abs=1e-12)


# --- a jerk limit's brackets ---------------------------------------------------------------------

def test_a_jerk_limits_junctions_are_bracketed_inside_their_intervals():
    """A jerk-limited rest-to-rest minimum time on Hermite–Simpson (a quadratic acceleration per
    interval, so the jerk's Bernstein coefficients sit at both ends of each interval): the jerk's
    arcs give brackets, and every bracket lies in the horizon with its ends on the collocation
    grid (mesh points and midpoints: the accelerations' points and the coefficients' abscissae).
    (Jerk limits take only the trapezoid and Hermite–Simpson, whose jerk polynomials have degree 0
    and 1, so the coefficients' abscissae ``k / max(deg, 1)`` equal ``k * max(deg, 1)`` there.)"""
    data = {"name": "jerk_brackets", "model": {"name": "point_mass"},
            "initial": {"q": [0.0], "qd": [0.0], "qdd": [0.0]}, "final": {"q": [1.0], "qd": [0.0], "qdd": [0.0]},
            "limits": {"qd_max": [1.0], "qdd_max": [1.0], "jerk_max": [10.0]},
            "horizon": {"T_min": 1.0, "T_max": 6.0, "T_guess": 3.0}, "cost": {"time": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 20, "tol": "off"}}
    bound = bind(parse_problem(data))
    sol = solve(bound.problem)
    assert sol.ok, sol.message
    nlp, _ = obtain(bound)
    assert dict(nlp.key.extras).get("jerk")
    found = junctions(bound, nlp, sol, None)
    assert found, "the jerk limit is active: its arcs begin and end somewhere"
    half = 0.5 / 20
    for a, b in found:
        assert 0.0 <= a < b <= 1.0, (a, b)
        assert abs(a / half - round(a / half)) < 1e-9 and abs(b / half - round(b / half)) < 1e-9, (a, b)
