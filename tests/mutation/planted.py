"""Faults planted by hand: the mutants mutmut cannot make, and the re-planting of the ones it made.

mutmut 3 leaves every decorated function unmutated (``functools.lru_cache``, ``property``: its
trampoline cannot wrap them) and never mutates module-level constants, so verify's integrators
(``_interval_rhs``, ``_rk4_step``, ``_interval_integrator``, ``_mapped``, all ``lru_cache``),
its accuracy constants and Radau's scheme get no mutant from it.  This script plants each fault
of :data:`FAULTS` (an exact text replacement in one file, which must occur exactly once) in a
scratch copy of the tree, runs the tests named for it, and reports it killed (the tests fail) or
survived.  The same list re-plants a mutmut survivor that a new test kills: the test is run on
the mutant, since an "after" mutmut run is not always repeated (docs/testing.md).

    python tests/mutation/planted.py                 # every fault
    python tests/mutation/planted.py --group verify  # one group
    python tests/mutation/planted.py --only rk4      # the faults whose id contains "rk4"

The unplanted copy runs every fault's tests first: a fault counts as killed only when those
tests pass without it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.mutation.run import EXCLUDED, copy_tree


@dataclass(frozen=True)
class Fault:
    """One planted fault: ``old`` replaced by ``new`` in ``file``; ``tests`` (pytest arguments) should fail."""

    id: str
    group: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    why: str  # the wrong answer the fault gives


VG = "planner/verify/grid.py"
VI = "planner/verify/integrators.py"
VS = "planner/verify/simulate.py"
VD = "planner/verify/dense.py"
VV = "planner/verify/verdict.py"
VT = ("tests/planner/verify/test_verify.py", "tests/planner/verify/test_faults.py")
TT = ("tests/planner/transcription/test_transcription.py",)

FAULTS: list[Fault] = [
    # --- verify: the lru_cache'd integrators mutmut skips ------------------------------------
    Fault("rhs_no_h", "verify", VI, "[h * ode(x, u, p_model)]", "[ode(x, u, p_model)]", VT,
          "the interval's dynamics in local time not scaled by its length h"),
    Fault("rhs_effort_degree", "verify", VI, "for k in range(degree + 1))", "for k in range(degree))", VT,
          "the effort polynomial's top coefficient dropped"),
    Fault("rhs_effort_power", "verify", VI, "u = sum(c[:, k] * s**k", "u = sum(c[:, k] * s**(k + 1)", VT,
          "the effort polynomial evaluated one power too high"),
    Fault("rk4_k2_time", "verify", VI, "k2 = f(x + ds / 2 * k1, s + ds / 2, p)", "k2 = f(x + ds / 2 * k1, s, p)", VT,
          "RK4's second stage takes the effort at the step's start"),
    Fault("rk4_weights", "verify", VI, "(k1 + 2 * k2 + 2 * k3 + k4)", "(k1 + k2 + 2 * k3 + 2 * k4)", VT,
          "RK4 weights of a different (inconsistent) rule"),
    Fault("rk4_k4_stage", "verify", VI, "k4 = f(x + ds * k3, s + ds, p)", "k4 = f(x + ds * k2, s + ds, p)", VT,
          "RK4's last stage from the second stage (order 2)"),
    Fault("cvodes_tolerance", "verify", VI, '{"abstol": 1e-11, "reltol": 1e-11,', '{"abstol": 1e-4, "reltol": 1e-4,', VT,
          "the CVODES path at tolerances 1e-4"),
    Fault("cvodes_grid", "verify", VI, "np.linspace(0.0, 1.0, per + 1)[1:].tolist()",
          "np.linspace(0.0, 1.0, per + 1)[:-1].tolist()", VT,
          "the CVODES outputs one dense point early (the interval's end never reached)"),
    Fault("rk4_output_slice", "verify", VI, "X[:, substeps - 1::substeps]", "X[:, ::substeps]", VT,
          "the RK4 outputs taken one step before each dense point"),
    Fault("rk4_step_times", "verify", VI, "ca.DM(np.arange(m) / m).T", "ca.DM(np.arange(1, m + 1) / m).T", VT,
          "each RK4 step evaluates the effort one step late"),
    Fault("chain_end_state", "verify", VS, "x_in[0] = xs[-1]", "x_in[0] = xs[0]", VT,
          "the open loop carries on from each interval's first dense point, not its end"),
    Fault("rk4_max_substeps", "verify", VI, "RK4_MAX_SUBSTEPS = 16", "RK4_MAX_SUBSTEPS = 2", VT,
          "step doubling stops after one doubling (CVODES for everything)"),
    Fault("sim_atol", "verify", VS, "SIM_ATOL = 1e-9", "SIM_ATOL = 1e-3", VT,
          "RK4 accepted at an error estimate of 1e-3"),
    Fault("sim_rtol", "verify", VS, "SIM_RTOL = 1e-3", "SIM_RTOL = 1.0", VT,
          "RK4 accepted when its error estimate is as large as the error it reports"),
    Fault("limit_rtol", "verify", VD, "LIMIT_RTOL = 1e-6", "LIMIT_RTOL = 1e-3", VT,
          "limits held within 0.1 %"),
    Fault("dense_per_interval", "verify", VG, "DENSE_PER_INTERVAL = 10", "DENSE_PER_INTERVAL = 2", VT,
          "two dense points per interval"),
    Fault("min_dense", "verify", VG, "MIN_DENSE = 2001", "MIN_DENSE = 11", VT,
          "a dense grid of 11 points on a one-interval trajectory"),
    Fault("default_defect_tol", "verify", "planner/problem/schema.py", "DEFAULT_TOL = 1e-3", "DEFAULT_TOL = 1e-1", VT,
          "a default defect tolerance (and refinement target) of 10 % of the actuator range"),
    # --- verify: one mutmut survivor per new test of tests/planner/verify/test_faults.py, re-planted -----
    Fault("local_64_sum", "verify-new", VS, "np.max(np.abs(fine - coarse), axis=(0, 2)) / 15.0",
          "np.max(np.abs(fine + coarse), axis=(0, 2)) / 15.0",
          ("tests/planner/verify/test_faults.py::test_an_exactly_integrable_motion_is_accepted_by_rk4_at_the_first_doubling",),
          "_local 64: the doubling estimate |fine + coarse| (RK4 never accepted, CVODES for everything)"),
    Fault("rk4_output_slice_new", "verify-new", VI, "X[:, substeps - 1::substeps]", "X[:, ::substeps]",
          ("tests/planner/verify/test_faults.py::test_each_rk4_output_is_the_exact_state_at_its_dense_point",),
          "the RK4 outputs taken one step before each dense point"),
    Fault("sim_rtol_new", "verify-new", VS, "SIM_RTOL = 1e-3", "SIM_RTOL = 1.0",
          ("tests/planner/verify/test_faults.py::test_the_local_error_on_a_fast_system_is_the_independent_integrations_to_the_accuracy_rk4_promises",),
          "RK4 accepted when its error estimate is as large as the error it reports"),
    Fault("sim_atol_new", "verify-new", VS, "SIM_ATOL = 1e-9", "SIM_ATOL = 1e-3",
          ("tests/planner/verify/test_faults.py::test_the_local_error_on_a_fast_system_is_the_independent_integrations_to_the_accuracy_rk4_promises",),
          "RK4 accepted at an error estimate of 1e-3"),
    Fault("jerk_67", "verify-new", VD, "return np.max(np.abs(vals) / h**2, axis=(0, 1))",
          "return np.max(np.abs(vals) * h**2, axis=(0, 1))",
          ("tests/planner/verify/test_faults.py::test_the_polynomial_jerk_of_each_joint_is_its_exact_largest_third_derivative",),
          "polynomial_jerk 67: the jerk scaled by h^2 instead of 1 / h^2"),
    Fault("verify_40", "verify-new", VV, "LIMIT_RTOL * np.maximum(1.0, bound.jerk_max)",
          "LIMIT_RTOL * np.maximum(2.0, bound.jerk_max)",
          ("tests/planner/verify/test_faults.py::test_a_jerk_limit_reports_exactly_its_excess_beyond_its_tolerance_and_zero_where_it_holds",),
          "verify 40: the jerk tolerance floored at 2 instead of 1"),
    Fault("dense_per_interval_new", "verify-new", VG, "DENSE_PER_INTERVAL = 10", "DENSE_PER_INTERVAL = 2",
          ("tests/planner/verify/test_faults.py::test_a_dense_grid_of_many_intervals_keeps_ten_points_in_each",), "two dense points per interval"),
    Fault("effort_scale_34", "verify-new", VD, "used = np.max(np.abs(tau), axis=0) if tau.size",
          "used = np.max(np.abs(tau), ) if tau.size",
          ("tests/planner/verify/test_faults.py::test_effort_scales_are_per_actuator_and_per_joint_without_limits",),
          "effort_scale 34: one largest effort for every actuator"),
    Fault("dense_25", "verify-new", VD, "scale = effort_scale(bound, tau, forces)", "scale = effort_scale(bound, tau, None)",
          ("tests/planner/verify/test_faults.py::test_a_motion_without_its_force_is_measured_against_the_force_it_needs",),
          "_dense 25: no force fallback for the effort scale"),
    Fault("defect_end_31", "verify-new", VD, "out[-1] = max(out[-1], rel[-1])", "out[-1] = max(out[-1], rel[+1])",
          ("tests/planner/verify/test_faults.py::test_a_defect_that_peaks_at_the_final_time_counts_in_the_last_interval",),
          "relative_defect_per_interval 31: the final point's defect left out"),
    Fault("limit_violations_13", "verify-new", VD, "values.shape[0] == 0:", "values.shape[0] == 1:",
          ("tests/planner/verify/test_faults.py::test_a_single_sample_beyond_a_limit_is_a_violation",), "limit_violations 13: one sample never checked"),
    Fault("verify_139", "verify-new", VV, "rel_defect <= tol),", "rel_defect < tol),",
          ("tests/planner/verify/test_faults.py::test_a_defect_exactly_at_the_tolerance_passes_and_notes_name_only_what_failed",),
          "verify 139: a defect at the tolerance fails"),
    Fault("verify_91", "verify-new", VV, "if v > 0]", "if v >= 0]",
          ("tests/planner/verify/test_faults.py::test_a_defect_exactly_at_the_tolerance_passes_and_notes_name_only_what_failed",),
          "verify 91: every limit listed as exceeded"),
    Fault("simulate_115", "verify-new", VS, 'out.note = f"forward simulation failed: {exc}"', "out.note = None",
          ("tests/planner/verify/test_faults.py::test_a_simulation_that_raises_is_reported_with_its_reason_and_no_errors",),
          "_simulate 115: a failed simulation reported silently"),
    Fault("dense_61", "verify-new", VD, "big if big > 0 else 1.0", "big if big > 1 else 1.0",
          ("tests/planner/verify/test_faults.py::test_an_ode_models_defect_is_relative_to_its_largest_rate_and_its_local_error_is_exact",),
          "_dense 61: an ODE's rate scale floored at 1"),
    Fault("verify_25", "verify-new", VV, "viol[check.name] = check.violation", "viol[check.name] = None",
          ("tests/planner/terms/test_task_space.py::test_a_clearance_below_the_margin_fails_verification_naming_the_obstacle_and_link",),
          "verify 25: a constraint block's dense check stored as None (outside the target: a UR5 solve)"),
    Fault("simulate_121", "verify-new", VS,
          'out.note = "open-loop simulation diverged or stopped early (reported, not judged)"', "out.note = None",
          ("tests/planner/verify/test_faults.py::test_an_open_loop_that_overflows_is_reported_as_diverged",),
          "_simulate 121: a diverged open loop reported silently"),
    Fault("generic_31", "verify-new", VS, 't_eval=t, rtol=1e-10, atol=1e-10)', "t_eval=t, rtol=1e-10, )",
          ("tests/planner/verify/test_faults.py::test_a_time_function_without_pieces_is_integrated_to_its_tolerance_of_1e_10",),
          "_simulate_generic 31: the generic path at scipy's default absolute tolerance 1e-6"),
    # --- transcription: the Scheme properties and radau() mutmut skips (property, lru_cache) --------
    Fault("state_points_radau", "transcription", "planner/transcription/base.py",
          "return c if self.includes_start else np.concatenate([[0.0], c])", "return c", TT,
          "Radau's state without its interval start"),
    Fault("integration_matrix_rows", "transcription", "planner/transcription/base.py",
          "for si in self.state_points[1:]]))", "for si in self.state_points[:-1]]))", TT,
          "the integration matrix at the state points before each one (a shifted Butcher table)"),
    Fault("quadrature_at_half", "transcription", "planner/transcription/base.py",
          "P.polyval(1.0, row) for row in self.integrated_basis", "P.polyval(0.5, row) for row in self.integrated_basis",
          TT, "the quadrature over half the interval"),
    Fault("integrated_basis_constant", "transcription", "planner/transcription/base.py",
          "out[j] = P.polyint(b[j])", "out[j] = P.polyint(b[j], k=0.01)", TT,
          "the integrated basis with an integration constant (integral not from 0)"),
    Fault("new_points", "transcription", "planner/transcription/base.py",
          "return len(self.state_points) - 1", "return len(self.state_points)", TT,
          "each interval adding its start to the global grid again"),
    Fault("hs_midpoint", "transcription", "planner/transcription/hermite_simpson.py", "(0.0, 0.5, 1.0)",
          "(0.0, 0.45, 1.0)", TT, "Hermite-Simpson's middle point off the middle (order 3, not 4)"),
    Fault("radau_gauss", "transcription", "planner/transcription/radau.py", 'ca.collocation_points(degree, "radau")',
          'ca.collocation_points(degree, "legendre")', TT, "Gauss-Legendre points for Radau (no point at 1)"),
    Fault("radau_degree_check", "transcription", "planner/transcription/radau.py", "if not 1 <= degree <= 9:",
          "if not 1 <= degree <= 10:", TT, "radau degree 10 accepted"),
    Fault("get_scheme_12", "transcription", "planner/transcription/__init__.py",
          'if method.startswith("radau") and method[5:].isdigit():', 'if method.startswith("radau") or method[5:].isdigit():',
          ("tests/planner/transcription/test_transcription.py::test_an_unknown_method_is_refused_by_its_name",),
          "get_scheme 12 (mutmut survivor): any name ending in digits taken for a Radau degree"),
    Fault("get_scheme_20", "transcription", "planner/transcription/__init__.py",
          'raise ValueError(f"unknown transcription {method!r}")', "raise ValueError(None)",
          ("tests/planner/transcription/test_transcription.py::test_an_unknown_method_is_refused_by_its_name",),
          "get_scheme 20 (mutmut survivor): the refusal without the method's name"),
    # --- trajectory: one mutmut survivor per new test of tests/planner/results/test_trajectory_pieces.py, re-planted ---
    Fault("pieces_of_1", "trajectory", "planner/results/trajectory.py", "if not isinstance(fn, CollocationTrajectory):",
          "if isinstance(fn, CollocationTrajectory):",
          ("tests/planner/results/test_trajectory_pieces.py::test_the_samples_of_a_collocation_trajectory_carry_its_own_polynomials",),
          "pieces_of 1: a collocation trajectory's own polynomials never exported"),
    Fault("pieces_of_11", "trajectory", "planner/results/trajectory.py",
          "qd = fn.qd_poly if fn.second_order else fn.q_poly.derivative()", "qd = fn.qd_poly",
          ("tests/planner/results/test_trajectory_pieces.py::test_a_first_order_trajectorys_pieces_differentiate_its_state",),
          "pieces_of 11: a first-order trajectory's qd polynomial exported as its velocity"),
    Fault("sample_15", "trajectory", "planner/results/trajectory.py", "if pieces is None and len(t) >= 2:",
          "if pieces is None and len(t) > 2:",
          ("tests/planner/results/test_trajectory_pieces.py::test_samples_of_a_function_without_pieces_get_hermite_and_linear_pieces_through_them",),
          "sample 15: no pieces through two samples"),
    Fault("sample_29", "trajectory", "planner/results/trajectory.py",
          "labels = column_labels(model) if model is not None else {}", "labels = {}",
          ("tests/planner/results/test_trajectory_pieces.py::test_samples_carry_the_models_joint_and_actuator_names_and_si_units",),
          "sample 29: the model's names and units dropped"),
    Fault("derivative_15", "trajectory", "planner/results/piecewise.py",
          "if c.shape[1] == 0:\n            c = np.zeros((self.coeffs.shape[0], 1, self.coeffs.shape[2]))",
          "if c.shape[1] == 1:\n            c = np.zeros((self.coeffs.shape[0], 1, self.coeffs.shape[2]))",
          ("tests/planner/results/test_trajectory_pieces.py::test_a_piecewise_polynomials_derivative_is_one_degree_lower_and_exact",),
          "PiecewisePolynomial.derivative 15: a linear polynomial's derivative taken as 0"),
    Fault("sample_times_27", "trajectory", "planner/results/trajectory.py", "1e-9 * max(1.0, final_time)",
          "1e-9 * max(2.0, final_time)",
          ("tests/planner/results/test_trajectory_pieces.py::test_the_last_sample_is_t_and_a_multiple_of_dt_within_1e_9_relative_of_it_is_merged",),
          "sample_times 27: a tolerance of 2e-9 s below T = 2"),
    Fault("collocation_evaluate_3", "trajectory", "planner/results/trajectory.py",
          "t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.final_time)\n        q = self.q_poly(t)",
          "t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), None, self.final_time)\n        q = self.q_poly(t)",
          ("tests/planner/verify/test_verify.py::test_collocation_trajectory_holds_its_ends_outside_0_T",),
          "CollocationTrajectory.evaluate 3: no clamp below 0 (an existing test the old -k left out)"),
    Fault("column_labels_21", "trajectory", "planner/results/trajectory.py", 'f"{u}/s" if u else "" for u in units',
          'f"{u}/s" if u else "XXXX" for u in units',
          ("tests/planner/results/test_trajectory_pieces.py::test_a_state_without_a_unit_keeps_its_rates_without_one",),
          "column_labels 21: a placeholder unit for a unitless state's rate"),
    Fault("column_labels_25", "trajectory", "planner/results/trajectory.py", 'f"{u}/s^2" if u else ""', 'f"{u}/s^2" if (u) or True else ""',
          ("tests/planner/results/test_trajectory_pieces.py::test_a_state_without_a_unit_keeps_its_rates_without_one",),
          "column_labels 25: \"/s^2\" for a unitless state's acceleration"),
    # --- collocation: the "not killed" survivors of docs/testing.md, re-planted -------------------
    Fault("multistart_97", "collocation", "planner/collocation/attempts.py", "then_fix=True)", "then_fix=None)",
          ("tests/planner/collocation/test_relax.py",), "the relaxed answer (another T) returned as the fixed-T answer"),
    Fault("run_attempts_49", "collocation", "planner/collocation/attempts.py",
          'r, st, dt = _ipopt(setup, np.array(r["x"]).ravel(), setup.lo, setup.hi, setup.weights, max_iter=max_iter)',
          "r, st, dt = _ipopt(setup, None, setup.lo, setup.hi, setup.weights, max_iter=max_iter)",
          ("tests/planner/collocation/test_relax.py",), "the fixed-T re-solve started from no point"),
    Fault("bounds_for_1", "collocation", "planner/collocation/setup.py", "if T_bounds == self.T_bounds:",
          "if T_bounds != self.T_bounds:",
          ("tests/planner/collocation/test_relax.py::test_a_fixed_time_problem_whose_first_starts_fail_is_solved_through_the_time_relaxation",),
          "the relaxation solved within the fixed-T bounds"),
    Fault("bounds_for_1_unit", "collocation", "planner/collocation/setup.py", "if T_bounds == self.T_bounds:",
          "if T_bounds != self.T_bounds:",
          ("tests/planner/collocation/test_relax.py::test_the_relaxations_bounds_free_the_final_time_only",),
          "the relaxation solved within the fixed-T bounds"),
    Fault("switching_times_97", "collocation", "planner/collocation/events.py",
          "out.append((float(at[0]), float(at[0]), float(at[0])))\n                continue",
          "out.append((float(at[0]), float(at[0]), float(at[0])))\n                break",
          ("tests/planner/collocation/test_switches.py",), "the switches after an actuator's first jump at a mesh point lost"),
    Fault("on_knot_1", "collocation", "planner/collocation/mesh.py", "return bool(np.min(np.abs(br - s)) < 1e-12)",
          "return bool(None)", ("tests/planner/collocation/test_switches.py",),
          "a switch on a mesh point never recognised (bracketed again, reported unresolved)"),
]


def _run(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[int, str, float]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(tree), CI="true")
    started = time.monotonic()
    try:
        out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *EXCLUDED, *tests],
                             cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "timeout", time.monotonic() - started
    lines = out.stdout.strip().splitlines()
    failed = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
    first = failed[0] if failed else (lines[-1] if lines else "")
    return out.returncode, first[:160], time.monotonic() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", default=None)
    parser.add_argument("--only", default=None, help="the faults whose id contains this text")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds for one fault's tests")
    args = parser.parse_args(argv)
    faults = [f for f in FAULTS if (args.group is None or f.group == args.group)
              and (args.only is None or args.only in f.id)]
    if not faults:
        parser.error("no fault matches")
    tree = Path(tempfile.mkdtemp(prefix="planted-"))
    survived = 0
    try:
        copy_tree(tree)
        for tests in dict.fromkeys(f.tests for f in faults):
            code, line, dt = _run(tree, tests, args.timeout)
            if code != 0:
                print(f"the unplanted tree fails {' '.join(tests)} ({line}): nothing to judge", flush=True)
                return 2
        print(f"{'fault':22s} {'verdict':9s} {'s':>6s}  first failure", flush=True)
        for f in faults:
            path = tree / f.file
            original = path.read_text("utf-8")
            if original.count(f.old) != 1:
                print(f"{f.id:22s} {'STALE':9s} {'':>6s}  {f.old!r} occurs {original.count(f.old)} times in {f.file}")
                survived += 1
                continue
            path.write_text(original.replace(f.old, f.new), "utf-8")
            try:
                code, line, dt = _run(tree, f.tests, args.timeout)
            finally:
                path.write_text(original, "utf-8")
            verdict = "killed" if code not in (0, 4, 5) else "SURVIVED"
            survived += verdict != "killed"
            print(f"{f.id:22s} {verdict:9s} {dt:6.1f}  {line if verdict == 'killed' else f.why}", flush=True)
    finally:
        shutil.rmtree(tree, ignore_errors=True)
    print(f"\n{len(faults) - survived} of {len(faults)} planted faults killed")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
