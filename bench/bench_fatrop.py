"""Structure-exploiting solvers on a stage-wise Hermite–Simpson NLP: fatrop and SQP + HPIPM against IPOPT.

Run: ``python -m bench.bench_fatrop [--N 100] [--problems pendulum cartpole acrobot chain7]``.
Writes bench/results/fatrop.md.

The question (issue 10, item 3): is making ``solver.name = "fatrop"`` work worth it?  One NLP per
problem, written here in the layout fatrop's structure detection needs, is solved by casadi's
``fatrop`` (``structure_detection = "auto"``), by ``ipopt`` (MUMPS), and by ``sqpmethod`` with the
``hpipm`` QP solver (the stage structure given explicitly); the same tolerance for all.
collocate's own IPOPT solve of the same problem (``planner.solve``, its in-memory SX build,
coarse start off) is the reference.  Per solver: iterations, wall time, time per iteration,
objective; the structure fatrop detected is printed, and a solve that is not stage-wise
(detected N != the problem's N) is flagged.

The stage-wise NLP (N stages and a final one; h = T / N; a *point* is ``[x, u, a]``: state,
input and, in the implicit form, the accelerations):

- stage k's state ``s_k = [T, point_k]``: a free final time is a state with T' = 0 (a fixed one
  is a constant), and the knot's input (and acceleration) belongs to the state because
  Hermite–Simpson uses both ends of an interval;
- stage k's controls ``v_k = [point_m, point_e]``: the interval's midpoint and its end;
- stage k's constraints, in this order: the gap-closing rows, each ``x_{k+1} - F(x_k, u_k)``:
  ``T_{k+1} - T_k``, ``x_{k+1} - (x_k + h/6 (f_k + 4 f_m + f_e))`` and ``[u, a]_{k+1} - [u, a]_e``
  (fatrop asks the first gap row of a stage to depend on that stage's state), then the path
  rows: the midpoint defect, ``x_e`` equal to the same end state, and, implicit form,
  ``ID(q, qd, a) - B u = 0`` at the midpoint and the end (stage 0 also at its start); explicit
  form: ``f = f_ode(x, u)``;
- bounds (limits on u, q, qd; the boundary states; T's range) are variable bounds;
- cost: ``effort * sum h/6 (|u_k|^2 + 4 |u_m|^2 + |u_e|^2) + time * T``.

The problems: bench/bench_drake.py's pendulum (free T), cart-pole (T = 2 s) and acrobot (free T),
and a 7-joint chain: the Franka Panda from example-robot-data (``make robots`` in the
checkout) point to point, free T in [0.2, 5] s, cost 1e-3 integral |u|^2 + T,
under the URDF's torque, velocity and joint limits; without example-robot-data a built-in planar
7-link chain is used instead (a line says so).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from bench.bench_drake import problems as drake_problems
from bench.report import write_result
from planner.collocation.setup import make_setup
from planner.collocation.guess import linear_guess
from planner.nlp.compiled import CACHE
from planner.problem import Bound, Problem, bind
from planner.solve import solve

ROOT = Path(__file__).resolve().parent.parent
PANDA_START = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]  # problems/panda_p2p_mintime.toml
PANDA_GOAL = [1.2, -0.2, 0.6, -1.6, 0.5, 2.2, 1.6]


def chain_problem(N: int) -> tuple[dict, str]:
    """The 7-joint problem: the Panda when example-robot-data is installed, else a planar 7-link chain."""
    from planner.dynamics.urdf import shipped_model  # checks the optional robots extra

    common = {"transcription": {"method": "hermite_simpson", "N": N}, "output": {"dt": 0.01},
              "solver": {"tol": 1e-8}, "cost": {"effort": 1e-3, "time": 1.0}}
    try:
        shipped_model("panda")
        return dict(common, name="panda", model={"robot": "panda"},
                    initial={"q": PANDA_START, "qd": [0.0] * 7}, final={"q": PANDA_GOAL, "qd": [0.0] * 7},
                    horizon={"T_min": 0.2, "T_max": 5.0, "T_guess": 1.5}), "Panda (example-robot-data)"
    except Exception as exc:  # noqa: BLE001 - the optional extra is missing: say so and use the built-in chain
        print(f"example-robot-data is not usable ({exc}); the 7-joint problem is a built-in planar_chain")
    n = 7
    params = {"masses": [1.0] * n, "lengths": [0.3] * n, "coms": [0.15] * n, "inertias": [0.0075] * n}
    return dict(common, name="planar_chain7", model={"name": "planar_chain", "params": params},
                initial={"q": [-math.pi / 2] + [0.0] * (n - 1), "qd": [0.0] * n},
                final={"q": [0.0] + [0.3] * (n - 1), "qd": [0.0] * n},
                horizon={"T_min": 0.5, "T_max": 5.0, "T_guess": 2.0}, limits={"tau_max": [40.0] * n}), \
        "planar 7-link chain (built in)"


def all_problems(N: int) -> dict[str, tuple[dict, str]]:
    """Problem data by short name, with a description."""
    out = {name: (data, name) for name, data in drake_problems(N).items()}
    out["chain7"] = chain_problem(N)
    return out


@dataclass
class StageNLP:
    """A stage-wise NLP with its bounds, start and layout.

    Attributes:
        nlp: casadi's ``{"x", "f", "g"}`` (SX).
        lbx, ubx, x0: variable bounds and start, shape (n_w,).
        lbg, ubg: constraint bounds, shape (n_g,) (all zero: equalities).
        equality: per constraint row, True (all of them: gap-closing rows and defects).
        N, ns, nv, ng: the stage structure: N stages of ``ns`` states and ``nv`` controls, then a
            final stage of ``ns`` states; ``ng[k]`` path rows of stage k (length N + 1).
        T_index: where the final time sits in ``w`` (the first stage's T); ``None`` when T is fixed.
        T_fixed: the final time when it is fixed.
    """

    nlp: dict
    lbx: np.ndarray
    ubx: np.ndarray
    x0: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    equality: list[bool]
    N: int
    ns: int
    nv: int
    ng: list[int]
    T_index: int | None = 0
    T_fixed: float = 0.0


def _fill(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` with its NaN entries taken from ``b`` (then zero)."""
    return np.nan_to_num(np.where(np.isnan(a), b, a))


def stagewise_nlp(bound: Bound, dynamics: str = "implicit") -> StageNLP:
    """The problem as the stage-wise Hermite–Simpson NLP described in the module docstring.

    Args:
        dynamics: ``implicit`` (accelerations ``a`` are variables at every point and
            ``ID(q, qd, a) = B u`` a path constraint, collocate's default) or ``explicit``
            (``x' = f_ode(x, u)``, a symbolic mass-matrix solve).

    The gap-closing rows read ``x_{k+1} - F(x_k, u_k)``: fatrop refuses the other sign; HPIPM (whose
    documentation writes ``A x + B u - I x_{k+1}``) iterated identically with either sign here.
    """
    pr, model = bound.problem, bound.model
    N, nx, nu, nq = pr.transcription.N, model.nx, model.nu, model.nq
    na = nq if dynamics == "implicit" else 0  # accelerations per point
    npt = nx + nu + na  # one point: [x, u, a]
    hz = pr.horizon
    free_T = hz.T is None
    nT = 1 if free_T else 0  # a fixed T is a constant, not a state with equal bounds (fatrop stalls on those)
    ns, nv = nT + npt, 2 * npt  # state [T, point_k]; controls [point_m, point_e]
    ng = 2 * nx + 2 * na  # two Hermite-Simpson defects, inverse dynamics at the midpoint and the end
    p = ca.DM(model.param_values)
    B = ca.DM(model.B)
    w = ca.SX.sym("w", N * (ns + nv) + ns)

    def stage(k):
        o = k * (ns + nv)
        return w[o:o + ns], (w[o + ns:o + ns + nv] if k < N else None)

    def split(pt):
        return pt[:nx], pt[nx:nx + nu], pt[nx + nu:]

    def f(pt):
        x, u, acc = split(pt)
        return model.f_ode(x, u, p) if na == 0 else ca.vertcat(x[nq:], acc)

    def residual(pt):
        x, u, acc = split(pt)
        return model.f_inverse_dynamics(x[:nq], x[nq:], acc, p) - B @ u

    T_lo, T_hi = (hz.T_min, hz.T_max) if free_T else (hz.T, hz.T)
    T_guess = hz.guess() if free_T else hz.T
    x_lo = np.concatenate([bound.q_min, -bound.qd_max])
    x_hi = np.concatenate([bound.q_max, bound.qd_max])
    pt_lo = np.concatenate([x_lo, bound.tau_min, np.full(na, -np.inf)])
    pt_hi = np.concatenate([x_hi, bound.tau_max, np.full(na, np.inf)])
    x0f, xff = _fill(bound.x0, bound.xf), _fill(bound.xf, bound.x0)
    tol = bound.final_tolerance

    def guess(frac):
        return np.concatenate([x0f + (xff - x0f) * frac, np.zeros(nu + na)])

    g, J, lbx, ubx, start, ngs = [], 0, [], [], [], []
    for k in range(N + 1):
        s, v = stage(k)
        T, pk = (s[0], s[1:]) if free_T else (hz.T, s)
        lo, hi = pt_lo.copy(), pt_hi.copy()
        if k == 0:
            fixed = np.flatnonzero(~np.isnan(bound.x0))
            lo[fixed] = hi[fixed] = bound.x0[fixed]
        if k == N:
            fixed = np.flatnonzero(~np.isnan(bound.xf))
            lo[fixed], hi[fixed] = bound.xf[fixed] - tol[fixed], bound.xf[fixed] + tol[fixed]
        lbx += [[T_lo] * nT, lo]
        ubx += [[T_hi] * nT, hi]
        start += [[T_guess] * nT, guess(k / N)]
        if v is None:
            break
        pm, pe = v[:npt], v[npt:]
        s1, _ = stage(k + 1)
        h = T / N
        fk, fm, fe = f(pk), f(pm), f(pe)
        xk, xm, xe = pk[:nx], pm[:nx], pe[:nx]
        x_next = xk + h / 6 * (fk + 4 * fm + fe)  # Hermite-Simpson's end state
        gap = ca.vertcat(*([s1[0] - T] if free_T else []), s1[nT:nT + nx] - x_next, s1[nT + nx:] - pe[nx:])
        rows = [gap,  # gap-closing first: every row x_{k+1} - F(x_k, u_k)
                xm - (xk + xe) / 2 - h / 8 * (fk - fe),
                xe - x_next]
        if na:
            rows += [residual(pm), residual(pe)] + ([residual(pk)] if k == 0 else [])
        g += rows
        ngs.append(ng + (na if k == 0 else 0))
        uk, um, ue = split(pk)[1], split(pm)[1], split(pe)[1]
        J += h / 6 * (ca.sumsqr(uk) + 4 * ca.sumsqr(um) + ca.sumsqr(ue))
        lbx += [pt_lo, pt_lo]
        ubx += [pt_hi, pt_hi]
        start += [guess((k + 0.5) / N), guess((k + 1) / N)]
    J = pr.cost.effort * J + (pr.cost.time * w[0] if free_T else pr.cost.time * hz.T)
    G = ca.vertcat(*g)
    n_g = int(G.numel())
    flat = [np.concatenate([np.atleast_1d(np.asarray(a, float)) for a in parts]) for parts in (lbx, ubx, start)]
    lo, hi, x0 = flat
    return StageNLP({"x": w, "f": J, "g": G}, lo, hi, np.clip(x0, lo, hi), np.zeros(n_g), np.zeros(n_g),
                    [True] * n_g, N, ns, nv, ngs + [0], 0 if free_T else None, T_guess)


@contextmanager
def _in_temp_dir():
    """Run in a scratch directory (casadi's fatrop interface writes ``nlp_hess_l.casadi`` to the cwd)."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="collocate-fatrop-") as d:
        os.chdir(d)
        try:
            yield
        finally:
            os.chdir(here)


def make_solver(kind: str, sn: StageNLP, tol: float, max_iter: int) -> ca.Function:
    """casadi's ``ipopt``, ``fatrop`` (structure detected) or ``sqpmethod`` + ``hpipm`` on ``sn``."""
    if kind == "ipopt":
        return ca.nlpsol("ipopt", "ipopt", sn.nlp, {
            "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.max_iter": max_iter, "ipopt.linear_solver": "mumps"})
    if kind == "fatrop":
        with _in_temp_dir():
            return ca.nlpsol("fatrop", "fatrop", sn.nlp, {
                "print_time": False, "structure_detection": "auto", "equality": sn.equality,
                "fatrop": {"tol": tol, "max_iter": max_iter, "print_level": 0}})
    if kind == "sqp_hpipm":
        qp = {"N": sn.N, "nx": [sn.ns] * (sn.N + 1), "nu": [sn.nv] * sn.N + [0], "ng": sn.ng,
              "error_on_fail": False, "hpipm": {"warm_start": 0, "iter_max": 100}}
        return ca.nlpsol("sqp", "sqpmethod", sn.nlp, {
            "qpsol": "hpipm", "qpsol_options": qp, "convexify_strategy": "regularize", "tol_pr": tol,
            "tol_du": tol, "max_iter": max_iter, "print_header": False, "print_iteration": False,
            "print_status": False, "print_time": False, "error_on_fail": False})
    raise ValueError(kind)


def run_solver(kind: str, sn: StageNLP, tol: float, max_iter: int, repeats: int) -> dict:
    """Build one solver and solve ``repeats`` times from the same start (the least CPU time counts).

    Times per iteration are CPU seconds of this process (the solvers run on one thread; on a shared
    machine the wall clock mostly measures the other processes); the wall time is kept too.
    """
    t = time.perf_counter()
    try:
        solver = make_solver(kind, sn, tol, max_iter)
    except RuntimeError as exc:
        return {"ok": False, "error": str(exc).splitlines()[-1][:200], "build": time.perf_counter() - t}
    build = time.perf_counter() - t
    best = None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        try:
            res = solver(x0=sn.x0, lbx=sn.lbx, ubx=sn.ubx, lbg=sn.lbg, ubg=sn.ubg)
        except RuntimeError as exc:
            return {"ok": False, "error": str(exc).splitlines()[-1][:200], "build": build}
        cpu, wall = time.process_time() - c, time.perf_counter() - t
        if best is None or cpu < best["cpu"]:
            best = {"cpu": cpu, "wall": wall, "res": res, "stats": solver.stats()}
    st, res = best["stats"], best["res"]
    iters = max(1, int(st.get("iter_count", 0) or 0))
    out = {"ok": bool(st.get("success", False)), "status": str(st.get("return_status", "?")), "build": build,
           "cpu": best["cpu"], "wall": best["wall"], "iterations": iters,
           "ms_per_iteration": 1e3 * best["cpu"] / iters, "wall_ms_per_iteration": 1e3 * best["wall"] / iters,
           "hess_ms_per_iteration": 1e3 * float(st.get("t_proc_nlp_hess_l", float("nan"))) / iters,
           "objective": float(res["f"]),
           "T": float(res["x"][sn.T_index]) if sn.T_index is not None else sn.T_fixed}
    if kind == "fatrop":
        out["structure"] = {"N": int(st.get("N", -1)), "nx": sorted(set(st.get("nx", []))),
                            "nu": sorted(set(st.get("nu", []))), "ng": sorted(set(st.get("ng", [])))}
        out["detected"] = out["structure"]["N"] == sn.N
        out["sd_ms_per_iteration"] = 1e3 * float(st.get("fatrop", {}).get("compute_sd_time", float("nan"))) / iters
    return out


def run_collocate(data: dict, dynamics: str, repeats: int) -> dict:
    """collocate's own IPOPT solve (in-memory SX build, coarse start off).

    ``planner.solve`` gives the status, objective, iterations and IPOPT's wall time (the fastest
    of ``repeats`` after the build); the CPU time per iteration is that of collocate's compiled
    solver called directly from the straight-line start (what the first attempt of a solve runs).
    """
    d = json.loads(json.dumps(data))
    d["transcription"]["coarse_start"] = "off"
    d["transcription"]["dynamics"] = dynamics
    d["solver"]["max_wall_time"] = 3600.0
    problem = Problem.model_validate(d)
    sols = [solve(problem) for _ in range(1 + repeats)]  # the first one builds the structure
    best = min(sols[1:], key=lambda s: s.stats.solve_time)
    it = max(1, best.stats.iterations or 1)
    bound = bind(problem)
    setup = make_setup(bound)
    w0 = np.clip(linear_guess(bound, setup.nlp, problem.horizon.guess()), setup.lo, setup.hi)
    cpus = []
    for _ in range(repeats):
        c = time.process_time()
        setup.nlp.solver(x0=w0, lbx=setup.lo, ubx=setup.hi, lbg=setup.lbg, ubg=setup.ubg, p=setup.params)
        cpus.append(time.process_time() - c)
    direct_it = max(1, int(setup.nlp.solver.stats()["iter_count"]))
    return {"ok": best.status.value in ("optimal", "acceptable"), "status": best.status.value,
            "build": sols[0].stats.build_time, "wall": best.stats.solve_time, "iterations": it,
            "wall_ms_per_iteration": 1e3 * best.stats.solve_time / it, "cpu": min(cpus), "direct_iterations": direct_it,
            "ms_per_iteration": 1e3 * min(cpus) / direct_it, "objective": best.objective, "T": best.final_time}


SOLVERS = ("fatrop", "ipopt", "sqp_hpipm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--problems", nargs="+", default=["pendulum", "cartpole", "acrobot", "chain7"])
    ap.add_argument("--dynamics", nargs="+", default=["implicit"], choices=["implicit", "explicit"],
                    help="the form of the stage-wise NLP (and of collocate's reference solve)")
    ap.add_argument("--solvers", nargs="+", default=["fatrop", "ipopt"], choices=SOLVERS,
                    help="sqp_hpipm is off by default: it did not converge here (see docs/engineering/performance.md)")
    ap.add_argument("--repeats", type=int, default=2, help="solves per solver (the fastest counts)")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--chain-explicit", action="store_true", help="also the 7-joint chain in the explicit form")
    ap.add_argument("--out", default="fatrop.md", help="the results file in bench/results/")
    args = ap.parse_args()
    os.environ["COLLOCATE_COMPILE"] = "off"  # collocate's reference: the in-memory SX build, like the NLP here
    missing = [s for s, ok in (("fatrop", ca.has_nlpsol("fatrop")), ("ipopt", ca.has_nlpsol("ipopt")),
                               ("sqp_hpipm", ca.has_conic("hpipm"))) if not ok]
    for s in missing:
        print(f"casadi {ca.__version__} has no {s} plugin: its column is skipped")
    solvers = [s for s in args.solvers if s not in missing]
    catalogue = all_problems(args.N)
    results = {}
    for name in args.problems:
        data, label = catalogue[name]
        for form in args.dynamics:
            if name == "chain7" and form == "explicit" and not args.chain_explicit:
                print("chain7 explicit skipped (its symbolic 7x7 mass-matrix solve took minutes to build and ~1 s "
                      "per iteration in a trial; --chain-explicit runs it)")
                continue
            CACHE.clear()
            bound = bind(Problem.model_validate(data))
            t = time.perf_counter()
            sn = stagewise_nlp(bound, form)
            row = {"label": f"{label} ({form})", "nlp_build": time.perf_counter() - t, "n_w": int(sn.x0.size),
                   "n_g": int(sn.lbg.size)}
            for kind in solvers:
                row[kind] = run_solver(kind, sn, data["solver"]["tol"], args.max_iter, args.repeats)
                print(name, form, kind, json.dumps(row[kind]), flush=True)
            row["collocate"] = run_collocate(data, form, args.repeats)
            print(name, form, "collocate", json.dumps(row["collocate"]), flush=True)
            results[(name, form)] = row
    text = report(results, args.N, solvers)
    print(text)
    print(f"written to {write_result(args.out, text)}")


def _cell(r: dict | None) -> str:
    if r is None:
        return "- | - | - | - | -"
    if "iterations" not in r:
        return f"failed: {r.get('error', '?')} | - | - | - | -"
    flag = "" if r["ok"] else f" ({r['status']})"
    return (f"{r['iterations']}{flag} | {r['wall'] * 1e3:.1f} | {r['ms_per_iteration']:.2f} | "
            f"{r['wall_ms_per_iteration']:.2f} | {r['objective']:.6g}")


def report(results: dict, N: int, solvers: list[str]) -> str:
    """The Markdown tables of one run."""
    cols = [*solvers, "collocate"]
    out = [f"# Structure-exploiting solvers on a stage-wise Hermite–Simpson NLP (N = {N}, tol 1e-8)", "",
           f"casadi {ca.__version__}; load average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())} "
           "(2 cores). Per iteration: CPU ms of this process (the least of the repeats), and wall ms. "
           "collocate: planner.solve's iterations, wall and objective; its CPU per iteration from its "
           "compiled solver called directly from the straight-line start.", "",
           "| problem | solver | iterations | solve wall ms | CPU ms / iteration | wall ms / iteration | objective |",
           "|---|---|---|---|---|---|---|"]
    for row in results.values():
        for c in cols:
            if c in row:
                out.append(f"| {row['label']} | {c} | {_cell(row[c])} |")
    out += ["", "Per-iteration CPU ratios (same run): fatrop / IPOPT on the same NLP, SQP+HPIPM / IPOPT, and "
            "collocate's own IPOPT (same dynamics form) / IPOPT on the stage-wise NLP; whole solves; fatrop's "
            "detected structure:", "",
            "| problem | variables, constraints | fatrop / IPOPT per iteration | SQP+HPIPM / IPOPT | "
            "collocate / stage-wise IPOPT | fatrop / IPOPT whole solve (CPU) | fatrop / collocate whole solve (CPU) | "
            "fatrop structure | Hessian eval CPU ms / iteration (fatrop; IPOPT) | fatrop search direction ms / iteration |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for row in results.values():
        ip = row.get("ipopt") or {}

        def ratio(r, base, key="ms_per_iteration"):
            return f"{r[key] / base[key]:.2f}" if r and base and key in r and key in base else "-"

        fa, sq, col = row.get("fatrop"), row.get("sqp_hpipm"), row.get("collocate")
        struct = (f"N={fa['structure']['N']} nx={fa['structure']['nx']} nu={fa['structure']['nu']} "
                  f"ng={fa['structure']['ng']}{'' if fa['detected'] else ' NOT stage-wise'}") if fa and "structure" in fa else "-"
        hess = (f"{fa.get('hess_ms_per_iteration', float('nan')):.2f}; {ip.get('hess_ms_per_iteration', float('nan')):.2f}"
                if fa and "iterations" in fa else "-")
        sd = f"{fa['sd_ms_per_iteration']:.2f}" if fa and "sd_ms_per_iteration" in fa else "-"
        col_cpu = dict(col, cpu=col["ms_per_iteration"] * col["iterations"] / 1e3) if col else None  # planner.solve's iterations
        out.append(f"| {row['label']} | {row['n_w']}, {row['n_g']} | {ratio(fa, ip)} | {ratio(sq, ip)} | "
                   f"{ratio(col, ip)} | {ratio(fa, ip, 'cpu')} | {ratio(fa, col_cpu, 'cpu')} | {struct} | {hess} | {sd} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
