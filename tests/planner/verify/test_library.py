"""Verification's compiled library (planner.verify.library, a ``fns-*`` disk-cache entry).

The compiled RK4 interval integrators and dense inverse dynamics are the in-memory functions
generated as C: every number a verification reports must be the in-memory one (the integrators
themselves are checked against CVODES and DOP853 in tests/planner/verify/test_verify.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.nlp import store as nlp_store
from planner.verify import grid as verify_grid, integrators as verify_integrators, simulate as verify_simulate, verdict as verify_verdict
from planner.collocation.one_mesh import solve_once
from planner.nlp.compiled import CACHE
from planner.problem import bind

CARTPOLE = {"name": "cartpole_small", "model": {"name": "cartpole", "params": {"m_cart": 1.0, "m_pole": 0.3, "l": 0.5}},
            "initial": {"q": [0.0, -np.pi / 2], "qd": [0.0, 0.0]}, "final": {"q": [1.0, np.pi / 2], "qd": [0.0, 0.0]},
            "horizon": {"T": 2.0}, "limits": {"tau_max": [20.0]}, "cost": {"effort": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 20, "coarse_start": "off"}}


def _report(v) -> dict:
    return {"defects": np.array(v.interval_defects), "local": np.array(v.interval_state_errors),
            "final": v.final_state_error, "deviation": v.max_state_deviation, "passed": v.passed,
            "limits": v.limit_violations}


@pytest.fixture
def solved(monkeypatch):
    """The cart-pole's answer (in memory) and its verification without a library."""
    monkeypatch.setenv("COLLOCATE_COMPILE", "off")
    bound = bind(CARTPOLE)
    _, fn = solve_once(bound, None, None, None)
    verify_integrators._libraries.clear()
    return bound, fn, _report(verify_verdict.verify(bound, fn))


def _use_cache(monkeypatch, directory, mode="sync"):
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(directory))
    monkeypatch.setenv("COLLOCATE_COMPILE", mode)
    verify_integrators._libraries.clear()
    CACHE.clear()


def test_a_compiled_verification_reports_the_in_memory_numbers_and_is_loaded_from_disk_next_time(
        solved, tmp_path, monkeypatch):
    """Rules out a library whose integrators take other steps, read the effort coefficients or
    the interval length out of order, or whose inverse dynamics use other parameters: any of
    them changes the local errors, the open-loop drift or the defects by far more than 1e-12."""
    bound, fn, in_memory = solved
    _use_cache(monkeypatch, tmp_path)
    used = {}  # which functions the verification ran: the library's, not equal in-memory ones
    model_type, open_loop = type(bound.model), verify_simulate._open_loop
    rows = model_type.inverse_dynamics_rows

    def spy_rows(self, q, qd, qdd, mapped=None):
        used["id"] = mapped
        return rows(self, q, qd, qdd, mapped)

    def spy_open_loop(F, x0, P):
        used["F"] = F
        return open_loop(F, x0, P)

    monkeypatch.setattr(model_type, "inverse_dynamics_rows", spy_rows)
    monkeypatch.setattr(verify_simulate, "_open_loop", spy_open_loop)
    compiled = _report(verify_verdict.verify(bound, fn))
    monkeypatch.setattr(model_type, "inverse_dynamics_rows", rows)
    monkeypatch.setattr(verify_simulate, "_open_loop", open_loop)
    (entry,) = nlp_store.entries(tmp_path, ("fns",))
    lib = verify_integrators.library(bound.model, 2, verify_grid._per_interval(np.asarray(fn.breakpoints)))
    assert lib is not None and set(lib) == {"verify_rk4_1", "verify_rk4_2", "verify_rk4_4", "verify_rk4_8",
                                            "verify_rk4_16", "verify_id_rows"}
    assert used["id"] is lib["verify_id_rows"]  # the dense defect came from the compiled inverse dynamics
    assert any(used["F"] is f for f in lib.values())  # and the simulations from a compiled integrator
    for name in ("defects", "local"):
        assert compiled[name] == pytest.approx(in_memory[name], rel=1e-12, abs=1e-14)
    assert compiled["final"] == pytest.approx(in_memory["final"], rel=1e-12, abs=1e-14)
    assert compiled["deviation"] == pytest.approx(in_memory["deviation"], rel=1e-12, abs=1e-14)
    assert compiled["passed"] == in_memory["passed"] and compiled["limits"] == in_memory["limits"]
    inode = entry.stat().st_ino
    verify_integrators._libraries.clear()  # as a fresh process: only the disk entry is left
    again = _report(verify_verdict.verify(bound, fn))
    assert entry.stat().st_ino == inode  # loaded, not recompiled (a compile renames a new file onto it)
    assert again["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)


def test_a_corrupt_library_is_deleted_and_verification_still_answers(solved, tmp_path, monkeypatch):
    """A garbage ``fns-`` entry (a crash mid-copy, another CasADi): verification gives the
    in-memory numbers, and the entry is deleted (so the next call compiles a whole one)."""
    bound, fn, in_memory = solved
    _use_cache(monkeypatch, tmp_path / "first")
    verify_verdict.verify(bound, fn)
    (whole,) = nlp_store.entries(tmp_path / "first", ("fns",))
    # the same entry, garbage, in another directory (a library this process has loaded is never
    # rewritten in place: entries are replaced by rename)
    (tmp_path / "other").mkdir()
    entry = tmp_path / "other" / whole.name
    entry.write_bytes(b"not a shared library")
    _use_cache(monkeypatch, tmp_path / "other", mode="auto")  # auto: a missing entry is only started, not awaited
    got = _report(verify_verdict.verify(bound, fn))
    assert got["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)
    assert not entry.exists() or entry.read_bytes() != b"not a shared library"


def test_no_library_without_a_writable_directory_or_with_compilation_off(solved, tmp_path, monkeypatch):
    bound, fn, in_memory = solved
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    _use_cache(monkeypatch, blocker / "cache")  # cannot be created
    assert verify_integrators.library(bound.model, 2, 100) is None
    assert _report(verify_verdict.verify(bound, fn))["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)
    _use_cache(monkeypatch, tmp_path, mode="off")
    assert verify_integrators.library(bound.model, 2, 100) is None and nlp_store.entries(tmp_path) == []


def test_prebuild_compiles_the_verification_library_of_the_problems_mesh(tmp_path, monkeypatch):
    """A service worker's prewarm (solver.prebuild) leaves the library a first query's
    verification of N = 20 intervals needs: 101 dense points per interval (2001 points in all)."""
    from planner.collocation import prebuild

    _use_cache(monkeypatch, tmp_path, mode="auto")  # a worker's default: prebuild must still wait for gcc
    fixed = dict(CARTPOLE, transcription=dict(CARTPOLE["transcription"], tol="off"))  # one mesh, one library
    bound = bind(fixed)
    prebuild(bound)
    assert len(nlp_store.entries(tmp_path, ("fns",))) == 1
    assert verify_integrators.prepare(bound.model, 2, 20) is True  # found: reported as there
    verify_integrators._libraries.clear()
    assert verify_integrators.library(bound.model, 2, 101) is not None
    assert nlp_store.clear() == 2 and nlp_store.entries(tmp_path) == []  # `collocate cache clear` removes it too


def _chain_answer(links: int):
    """A small planar_chain point-to-point motion (N = 10, trapezoidal) solved in memory."""
    bound = bind({"name": f"chain{links}", "model": {"name": "planar_chain",
                                                     "params": {"masses": [1.0] * links, "lengths": [0.5] * links,
                                                                "coms": [0.25] * links, "inertias": [0.02] * links}},
                  "initial": {"q": [0.0] * links, "qd": [0.0] * links},
                  "final": {"q": [0.3] * links, "qd": [0.0] * links}, "horizon": {"T": 1.0},
                  "cost": {"effort": 1.0}, "transcription": {"method": "trapezoidal", "N": 10, "coarse_start": "off"}})
    return bound, solve_once(bound, None, None, None)[1]


def test_each_structure_gets_its_own_library_in_one_process(tmp_path, monkeypatch):
    """Two chains of the same family (2 and 3 links: same name, effort degree and dense points) and
    the cart-pole on two meshes (N = 20 and 40: other dense points), verified in one process with
    the library: every answer's numbers are its in-memory ones, from four entries.  Rules out a
    library key or entry name that leaves out the structure or the mesh (one structure's
    integrator would run on another's states and fail or give other errors)."""
    monkeypatch.setenv("COLLOCATE_COMPILE", "off")
    cart20 = bind(CARTPOLE)
    data40 = {**CARTPOLE, "transcription": {**CARTPOLE["transcription"], "N": 40}}
    cart40 = bind(data40)
    cases = [_chain_answer(2), _chain_answer(3), (cart20, solve_once(cart20, None, None, None)[1]),
             (cart40, solve_once(cart40, None, None, None)[1])]
    verify_integrators._libraries.clear()
    expected = [_report(verify_verdict.verify(b, fn)) for b, fn in cases]
    _use_cache(monkeypatch, tmp_path)
    for (b, fn), want in zip(cases, expected):
        got = _report(verify_verdict.verify(b, fn))
        assert got["local"] == pytest.approx(want["local"], rel=1e-12, abs=1e-14)
        assert got["defects"] == pytest.approx(want["defects"], rel=1e-12, abs=1e-14)
        assert got["final"] == pytest.approx(want["final"], rel=1e-12, abs=1e-14)
    assert len(nlp_store.entries(tmp_path, ("fns",))) == 4


def test_an_ode_model_and_a_time_function_without_pieces_verify_with_compilation_on(tmp_path, monkeypatch):
    """An explicit ODE model has no inverse dynamics: its library holds the integrators only (a
    library that asks for an inverse dynamics fails for it, and one that lists it cannot load).  A
    third-party time function without effort pieces has no library at all, and is still verified."""
    from types import SimpleNamespace

    from planner.dynamics import list_models, register_ode_model
    from planner.results.piecewise import PiecewisePolynomial
    from planner.results.trajectory import CollocationTrajectory

    if "decay_ode" not in list_models():
        register_ode_model("decay_ode", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0})
    bound = bind({"model": {"name": "decay_ode", "params": {"a": 0.5}}, "initial": {"q": [1.0]},
                  "final": {"q": [1.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0}})
    br = np.linspace(0.0, 1.0, 9)
    x = PiecewisePolynomial(br, np.tile([[[1.0]]], (8, 1, 1)))
    u = PiecewisePolynomial(br, np.tile([[[0.5 + 0.1]], [[0.0]]], (8, 1, 1)).reshape(8, 2, 1))  # 0.1 above hold
    fn = CollocationTrajectory(1.0, br, "test", x, x, u, second_order=False)
    monkeypatch.setenv("COLLOCATE_COMPILE", "off")
    verify_integrators._libraries.clear()
    want = _report(verify_verdict.verify(bound, fn))
    _use_cache(monkeypatch, tmp_path)
    got = _report(verify_verdict.verify(bound, fn))
    lib = verify_integrators.library(bound.model, 1, verify_grid._per_interval(br))
    assert lib is not None and "verify_id_rows" not in lib
    assert got["local"] == pytest.approx(want["local"], rel=1e-12, abs=1e-15) and max(got["local"]) > 1e-3
    plain = SimpleNamespace(final_time=1.0, breakpoints=br, interpolation="plain", evaluate=fn.evaluate)
    v = verify_verdict.verify(bound, plain)
    assert v.max_local_state_error is None and v.final_state_error is not None


def test_auto_mode_answers_at_once_and_loads_the_library_once_the_background_compile_is_done(
        solved, tmp_path, monkeypatch):
    """COLLOCATE_COMPILE=auto (the default): a missing library is left to a detached compiler and
    this call runs the in-memory functions (a library call that waited for gcc would put the
    compile in a solve's verification time); once the entry exists a later call loads it."""
    import time

    bound, fn, in_memory = solved
    _use_cache(monkeypatch, tmp_path, mode="auto")
    started = []
    compile_entry = nlp_store.compile_entry

    def counted(source, target, wait):
        started.append(wait)
        return compile_entry(source, target, wait)

    monkeypatch.setattr(nlp_store, "compile_entry", counted)
    per = verify_grid._per_interval(np.asarray(fn.breakpoints))
    assert verify_integrators.library(bound.model, 2, per) is None
    assert nlp_store.entries(tmp_path, ("fns",)) == []  # not compiled in this call
    assert verify_integrators.library(bound.model, 2, per) is None and started == [False]  # one detached compile, not two
    deadline = time.monotonic() + 240.0
    while not nlp_store.entries(tmp_path, ("fns",)) or any(tmp_path.glob("gen_*.c")):
        assert time.monotonic() < deadline, "the detached compile did not finish"
        time.sleep(0.2)
    assert verify_integrators.library(bound.model, 2, per) is not None


def test_a_wait_compiles_now_even_while_a_background_compile_of_the_entry_runs(solved, tmp_path, monkeypatch):
    """A worker's prebuild after this process left the same entry to a detached compiler: the
    wait compiles it now (both write by rename, so either whole library may win)."""
    bound, fn, _ = solved
    _use_cache(monkeypatch, tmp_path, mode="auto")
    per = verify_grid._per_interval(np.asarray(fn.breakpoints))
    assert verify_integrators.library(bound.model, 2, per) is None
    assert verify_integrators.library(bound.model, 2, per, wait=True) is not None


def test_function_library_is_none_with_compilation_off_or_without_a_compiler(tmp_path, monkeypatch):
    import casadi as ca

    x = ca.SX.sym("x")
    make = lambda: [ca.Function("twice", [x], [2 * x])]
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("COLLOCATE_COMPILE", "off")
    assert nlp_store.function_library(("t", "off"), ("twice",), make, wait=True) is None
    monkeypatch.setenv("COLLOCATE_COMPILE", "sync")
    monkeypatch.setattr(nlp_store, "compiler_available", lambda: False)
    assert nlp_store.function_library(("t", "no compiler"), ("twice",), make, wait=True) is None
    assert list(tmp_path.iterdir()) == []  # nothing written either time
    monkeypatch.setattr(nlp_store, "compiler_available", lambda: True)
    lib = nlp_store.function_library(("t", "on"), ("twice",), make, wait=True)
    assert float(lib["twice"](3.0)) == 6.0
