"""Verification's compiled library (planner.verify.library, a ``fns-*`` disk-cache entry).

The compiled RK4 interval integrators and dense inverse dynamics are the in-memory functions
generated as C: every number a verification reports must be the in-memory one (the integrators
themselves are checked against CVODES and DOP853 in tests/test_verify.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from planner import cache, verify
from planner.collocation.solver import solve_once
from planner.nlp import CACHE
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
    verify._libraries.clear()
    return bound, fn, _report(verify.verify(bound, fn))


def _use_cache(monkeypatch, directory, mode="sync"):
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(directory))
    monkeypatch.setenv("COLLOCATE_COMPILE", mode)
    verify._libraries.clear()
    CACHE.clear()


def test_a_compiled_verification_reports_the_in_memory_numbers_and_is_loaded_from_disk_next_time(
        solved, tmp_path, monkeypatch):
    """Rules out a library whose integrators take other steps, read the effort coefficients or
    the interval length out of order, or whose inverse dynamics use other parameters: any of
    them changes the local errors, the open-loop drift or the defects by far more than 1e-12."""
    bound, fn, in_memory = solved
    _use_cache(monkeypatch, tmp_path)
    used = {}  # which functions the verification ran: the library's, not equal in-memory ones
    model_type, open_loop = type(bound.model), verify._open_loop
    rows = model_type.inverse_dynamics_rows

    def spy_rows(self, q, qd, qdd, mapped=None):
        used["id"] = mapped
        return rows(self, q, qd, qdd, mapped)

    def spy_open_loop(F, x0, P):
        used["F"] = F
        return open_loop(F, x0, P)

    monkeypatch.setattr(model_type, "inverse_dynamics_rows", spy_rows)
    monkeypatch.setattr(verify, "_open_loop", spy_open_loop)
    compiled = _report(verify.verify(bound, fn))
    monkeypatch.setattr(model_type, "inverse_dynamics_rows", rows)
    monkeypatch.setattr(verify, "_open_loop", open_loop)
    (entry,) = cache.entries(tmp_path, ("fns",))
    lib = verify.library(bound.model, 2, verify._per_interval(np.asarray(fn.breakpoints)))
    assert lib is not None and set(lib) == {"verify_rk4_1", "verify_rk4_2", "verify_rk4_4", "verify_rk4_8",
                                            "verify_rk4_16", "verify_id_rows"}
    assert used["id"] is lib["verify_id_rows"]  # the dense defect came from the compiled inverse dynamics
    assert any(used["F"] is f for f in lib.values())  # and the simulations from a compiled integrator
    for name in ("defects", "local"):
        assert compiled[name] == pytest.approx(in_memory[name], rel=1e-12, abs=1e-14)
    assert compiled["final"] == pytest.approx(in_memory["final"], rel=1e-12, abs=1e-14)
    assert compiled["deviation"] == pytest.approx(in_memory["deviation"], rel=1e-12, abs=1e-14)
    assert compiled["passed"] == in_memory["passed"] and compiled["limits"] == in_memory["limits"]
    stamp = entry.stat().st_mtime_ns
    verify._libraries.clear()  # as a fresh process: only the disk entry is left
    again = _report(verify.verify(bound, fn))
    assert entry.stat().st_mtime_ns == stamp  # loaded, not recompiled
    assert again["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)


def test_a_corrupt_library_is_deleted_and_verification_still_answers(solved, tmp_path, monkeypatch):
    """A garbage ``fns-`` entry (a crash mid-copy, another CasADi): verification gives the
    in-memory numbers, and the entry is deleted (so the next call compiles a whole one)."""
    bound, fn, in_memory = solved
    _use_cache(monkeypatch, tmp_path / "first")
    verify.verify(bound, fn)
    (whole,) = cache.entries(tmp_path / "first", ("fns",))
    # the same entry, garbage, in another directory (a library this process has loaded is never
    # rewritten in place: entries are replaced by rename)
    (tmp_path / "other").mkdir()
    entry = tmp_path / "other" / whole.name
    entry.write_bytes(b"not a shared library")
    _use_cache(monkeypatch, tmp_path / "other", mode="auto")  # auto: a missing entry is only started, not awaited
    got = _report(verify.verify(bound, fn))
    assert got["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)
    assert not entry.exists() or entry.read_bytes() != b"not a shared library"


def test_no_library_without_a_writable_directory_or_with_compilation_off(solved, tmp_path, monkeypatch):
    bound, fn, in_memory = solved
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    _use_cache(monkeypatch, blocker / "cache")  # cannot be created
    assert verify.library(bound.model, 2, 100) is None
    assert _report(verify.verify(bound, fn))["local"] == pytest.approx(in_memory["local"], rel=1e-12, abs=1e-14)
    _use_cache(monkeypatch, tmp_path, mode="off")
    assert verify.library(bound.model, 2, 100) is None and cache.entries(tmp_path) == []


def test_prebuild_compiles_the_verification_library_of_the_problems_mesh(tmp_path, monkeypatch):
    """A service worker's prewarm (solver.prebuild) leaves the library a first query's
    verification of N = 20 intervals needs: 101 dense points per interval (2001 points in all)."""
    from planner.collocation import prebuild

    _use_cache(monkeypatch, tmp_path)
    bound = bind(CARTPOLE)
    prebuild(bound)
    assert len(cache.entries(tmp_path, ("fns",))) == 1
    monkeypatch.setenv("COLLOCATE_COMPILE", "auto")  # now only a present entry can be found
    verify._libraries.clear()
    assert verify.library(bound.model, 2, 101) is not None
    assert cache.clear() == 2 and cache.entries(tmp_path) == []  # `collocate cache clear` removes it too
