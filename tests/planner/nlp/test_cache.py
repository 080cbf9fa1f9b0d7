"""The disk cache of compiled NLPs and primal-dual warm starts.

The compiled library is checked against the in-memory SX build of the same problem (a second
implementation of the same NLP functions); warm starts against IPOPT's own iteration count.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import planner
from collocate.cli import build_parser
from planner.nlp import builder as nlp_builder, store as nlp_store
from planner.nlp.compiled import CACHE
from planner.results.solution import Solution

PENDULUM = {"name": "pendulum_small", "model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
            "initial": {"q": [-np.pi / 2], "qd": [0.0]}, "final": {"q": [np.pi / 2], "qd": [0.0]},
            "horizon": {"T_min": 1.0, "T_max": 10.0, "T_guess": 4.0}, "limits": {"tau_max": [3.0]},
            "cost": {"effort": 1.0, "time": 1.0}, "transcription": {"N": 10, "coarse_start": "off", "tol": "off"}}


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """An empty cache directory, compilation on and waited for, and an empty per-process cache."""
    d = tmp_path / "cache"
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(d))
    monkeypatch.setenv("COLLOCATE_COMPILE", "sync")
    CACHE.clear()
    yield d
    CACHE.clear()


@pytest.fixture(scope="module")
def compiled_entry(tmp_path_factory) -> Path:
    """The library of PENDULUM, compiled once for the module (tests copy it, never change it)."""
    d = tmp_path_factory.mktemp("compiled")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COLLOCATE_CACHE_DIR", str(d))
        mp.setenv("COLLOCATE_COMPILE", "sync")
        CACHE.clear()
        planner.solve(PENDULUM)
        CACHE.clear()
    (entry,) = nlp_store.entries(d, ("nlp",))  # (the verification library is the other entry)
    return entry


def _source_of(problem) -> str:
    from planner.nlp.builder import obtain as compiled_nlp
    from planner.problem import Problem, bind
    return compiled_nlp(bind(Problem.model_validate(problem)))[0].source


def test_compiled_library_gives_the_in_memory_answer_and_is_loaded_not_recompiled(compiled_entry, monkeypatch):
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(compiled_entry.parent))
    monkeypatch.setenv("COLLOCATE_COMPILE", "sync")
    inode = compiled_entry.stat().st_ino
    CACHE.clear()  # as in a fresh process: only the disk entry is left
    compiled = planner.solve(PENDULUM)
    assert compiled.ok and _source_of(PENDULUM) == "disk"
    assert compiled_entry.stat().st_ino == inode  # loaded, not recompiled (a compile renames a new file onto it)
    monkeypatch.setenv("COLLOCATE_COMPILE", "off")
    CACHE.clear()
    in_memory = planner.solve(PENDULUM)
    assert _source_of(PENDULUM) == "sx"
    assert abs(compiled.objective - in_memory.objective) < 1e-7 * abs(in_memory.objective)
    CACHE.clear()


def test_a_corrupt_entry_is_rebuilt(compiled_entry, cache_dir):
    # this structure's entry, garbage, in an empty directory (a library already loaded by this
    # process is never rewritten in place: entries are replaced by rename)
    cache_dir.mkdir()
    (cache_dir / compiled_entry.name).write_bytes(b"not a shared library")
    sol = planner.solve(PENDULUM)
    assert sol.ok and _source_of(PENDULUM) == "disk"
    assert ca.external("x_full", str(cache_dir / compiled_entry.name)).n_in() == 2  # a whole library again


def _graph_shape(problem):
    from planner.nlp.key import scheme_of, structure_key
    from planner.nlp.graph import graph_of
    from planner.problem import Problem, bind
    bound = bind(Problem.model_validate(problem))
    scheme = scheme_of(bound)
    key, _ = structure_key(bound, scheme)
    return graph_of(key, bound.model, scheme, ca.MX).shape, scheme, key.N


def test_a_loaded_entry_stores_its_shape_and_the_next_load_does_not_build_the_graph(compiled_entry, cache_dir,
                                                                                    monkeypatch):
    from planner.nlp import builder as nlp_builder
    from planner.nlp.layout import Shape
    cache_dir.mkdir()
    shutil.copy(compiled_entry, cache_dir / compiled_entry.name)  # the library alone, no sidecar
    first = planner.solve(PENDULUM)
    sidecar = nlp_builder.shape_path(cache_dir / compiled_entry.name)
    assert first.ok and _source_of(PENDULUM) == "disk" and sidecar.exists()
    truth, scheme, N = _graph_shape(PENDULUM)
    stored = Shape.from_data(__import__("json").loads(sidecar.read_text()), scheme, N)
    assert stored.layout.blocks == truth.layout.blocks and stored.layout.size == truth.layout.size
    assert {k: v.tolist() for k, v in stored.layout.columns.items()} == \
        {k: v.tolist() for k, v in truth.layout.columns.items()}
    assert stored.g_blocks == truth.g_blocks and (stored.n_g, stored.n_p, stored.x_shape) == \
        (truth.n_g, truth.n_p, truth.x_shape)
    assert np.array_equal(stored.grid.f_grid, truth.grid.f_grid)
    CACHE.clear()  # a fresh process: the library and its sidecar only

    def no_graph(*args, **kwargs):
        raise AssertionError("the graph was built although the entry's shape is stored")

    monkeypatch.setattr(nlp_builder, "graph_of", no_graph)
    again = planner.solve(PENDULUM)
    assert again.ok and _source_of(PENDULUM) == "disk"
    assert abs(again.objective - first.objective) < 1e-12 * abs(first.objective)
    assert np.array_equal(again.multipliers.x, first.multipliers.x)


@pytest.mark.parametrize("damage", ["garbage", "wrong sizes"])
def test_a_damaged_shape_sidecar_is_rebuilt_with_its_entry(compiled_entry, cache_dir, damage):
    import json
    cache_dir.mkdir()
    entry = cache_dir / compiled_entry.name
    shutil.copy(compiled_entry, entry)
    truth, _, _ = _graph_shape(PENDULUM)
    data = truth.to_data()
    data["n_g"] += 1
    nlp_builder.shape_path(entry).write_text("{not json" if damage == "garbage" else json.dumps(data))
    sol = planner.solve(PENDULUM)
    assert sol.ok and _source_of(PENDULUM) == "disk"
    assert json.loads(nlp_builder.shape_path(entry).read_text()) == truth.to_data()  # a true sidecar again
    assert ca.external("x_full", str(entry)).n_in() == 2


def test_an_unwritable_cache_directory_means_no_caching_not_a_failure(tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(blocker / "cache"))  # cannot be created
    monkeypatch.setenv("COLLOCATE_COMPILE", "sync")
    CACHE.clear()
    sol = planner.solve(PENDULUM)
    assert sol.ok and _source_of(PENDULUM) == "sx"
    assert nlp_store.writable_dir() is None
    CACHE.clear()


def test_two_compilers_writing_one_entry_leave_one_whole_library(tmp_path):
    x = ca.SX.sym("x", 2)
    f = ca.Function("x_full", [x, ca.SX.sym("p")], [3 * x])
    target = tmp_path / "nlp-same.so"
    sources = [nlp_store.generate([f], tmp_path) for _ in range(2)]
    threads = [threading.Thread(target=nlp_store.compile_entry, args=(s, target, True)) for s in sources]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nlp-same.so"]  # no sources or partial files left
    assert float(ca.external("x_full", str(target))([1.0, 2.0], 0.0)[1]) == 6.0


def test_cache_command_shows_and_clears_the_entries(compiled_entry, cache_dir, capsys):
    cache_dir.mkdir()
    shutil.copy(compiled_entry, cache_dir / compiled_entry.name)
    assert nlp_store.info()["entries"] == 1
    parser = build_parser()
    for action in ("info", "clear"):
        args = parser.parse_args(["cache", action])
        assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "entries: 1" in out and "removed 1 entries" in out
    assert nlp_store.entries(cache_dir) == []


def test_identical_repeat_warm_started_with_multipliers_takes_at_most_3_iterations():
    first = planner.solve(PENDULUM)
    assert first.multipliers is not None
    restored = Solution.from_json(first.to_json())  # the multipliers survive JSON
    again = planner.solve(PENDULUM, warm_start=restored)
    assert again.ok and again.stats.iterations <= 3
    assert again.objective == pytest.approx(first.objective, rel=1e-8)


def test_neighbour_query_warm_started_with_multipliers_converges_in_few_iterations():
    first = planner.solve(PENDULUM)
    moved = dict(PENDULUM, initial={"q": [-np.pi / 2 + 0.05], "qd": [0.0]})
    warm = planner.solve(moved, warm_start=first)
    cold = planner.solve(moved)
    assert warm.ok and cold.ok
    # from the straight line this N = 20 mesh finds a worse local optimum; the warm start stays
    # on the branch of the first answer
    assert warm.objective <= cold.objective * (1 + 1e-9)
    assert abs(warm.objective - first.objective) < 0.05 * first.objective  # a small move, a small change
    assert warm.stats.iterations <= 10 < cold.stats.iterations


def test_default_mode_solves_in_memory_and_a_detached_process_fills_the_cache(cache_dir, monkeypatch):
    monkeypatch.setenv("COLLOCATE_COMPILE", "auto")
    first = planner.solve(PENDULUM)
    assert first.ok and _source_of(PENDULUM) == "mx"  # this process did not wait for a compiler
    deadline = time.monotonic() + 240.0
    while not nlp_store.entries(cache_dir, ("nlp",)) or any(cache_dir.glob("gen_*.c")):
        assert time.monotonic() < deadline, "the detached compile did not finish"
        time.sleep(0.2)
    again = planner.solve(PENDULUM)  # the same process swaps its in-memory NLP for the library
    assert _source_of(PENDULUM) == "disk"
    # the in-memory MX graph is the library's own: the same bits before and after the compile, so a
    # multimodal problem cannot change its local optimum when the library arrives (an SX build
    # differs in the last digits: 9.533340592028447 against 9.533340592028445 on bench_drake's pendulum)
    assert again.objective == first.objective
    assert np.array_equal(again.multipliers.x, first.multipliers.x)
    assert np.array_equal(again.multipliers.lam_g, first.multipliers.lam_g)


def test_every_shipped_collocation_problem_builds_its_mx_graph():
    """The MX graph is what a library is generated from and what auto mode solves in memory: each
    shipped collocation problem builds it and its solver.  Rules out SX-only code in a cost term or
    constraint block (the final-state cost mixed an SX constant into the MX graph, so
    point_mass_lqr failed whenever it was compiled)."""
    from planner.nlp.key import scheme_of, structure_key
    from planner.nlp.compiled import build_nlp
    from planner.problem import bind

    built = []
    for path in sorted((Path(__file__).resolve().parents[3] / "problems").glob("*.toml")):
        problem = planner.load_problem(path)
        if not problem.method.startswith("collocation"):
            continue
        bound = bind(problem)
        scheme = scheme_of(bound)
        key, opts = structure_key(bound, scheme)
        nlp = build_nlp(key, bound.model, scheme, opts, "mx")
        assert nlp.source == "mx" and nlp.layout.size > 0, path.name
        built.append(path.stem)
    assert "point_mass_lqr" in built and len(built) >= 12


def test_cache_hit_is_true_only_for_a_structure_cached_before_this_solve():
    """The first solve of a structure whose refinement rounds reuse its NLP (five rounds on one
    mesh size) reports no cache hit; the next solve of it does.  Rules out the old report, in
    which a later round's reuse of the NLP built by the same solve made the first ever solve
    "(cached NLP)"."""
    from planner.problem import load_problem, with_overrides
    from planner.solve import solve
    from tests.support import REPO

    problem = with_overrides(load_problem(REPO / "problems" / "double_integrator_mintime.toml"),
                             {"transcription.tol": 1e-6, "transcription.N": 21})
    CACHE.clear()
    first = solve(problem)
    assert len(first.stats.rounds) > 1 and len({r.intervals for r in first.stats.rounds}) == 1
    assert first.stats.cache_hit is False
    assert solve(problem).stats.cache_hit is True


# --- the bound (COLLOCATE_CACHE_MAX) and the background compiles -----------------------------------

def _fake_entries(directory: Path, sizes: dict[str, int]) -> dict[str, Path]:
    """Entries of the given sizes (bytes, library and sidecar together), used in the order given."""
    directory.mkdir(parents=True, exist_ok=True)
    out = {}
    for k, (name, size) in enumerate(sizes.items()):
        lib = directory / f"nlp-{name}.so"
        lib.write_bytes(b"x" * (size - 10))
        lib.with_suffix(".json").write_bytes(b"y" * 10)
        os.utime(lib, (1_000_000 + k, 1_000_000 + k))
        out[name] = lib
    return out


@pytest.mark.parametrize("text, expected", [(None, nlp_store.DEFAULT_MAX_BYTES), ("2G", 2 * 1024 ** 3),
                                            ("1.5M", int(1.5 * 1024 ** 2)), ("4096", 4096), ("none", None),
                                            ("0", None), ("lots", nlp_store.DEFAULT_MAX_BYTES), ("off", None),
                                            (" OFF ", None), ("Unbounded", None), ("None", None), ("800k", 800 * 1024)])
def test_the_bound_reads_sizes_and_none(text, expected, monkeypatch):
    if text is None:
        monkeypatch.delenv("COLLOCATE_CACHE_MAX", raising=False)
    else:
        monkeypatch.setenv("COLLOCATE_CACHE_MAX", text)
    assert nlp_store.max_bytes() == expected


def test_the_least_recently_used_entries_go_first_and_the_new_one_stays(tmp_path, monkeypatch):
    """Rules out evicting by name or size, counting only the libraries, or deleting the entry
    just compiled (the oldest here, as a compile that took long would be)."""
    files = _fake_entries(tmp_path, {"a": 300, "b": 300, "c": 300, "d": 300})
    nlp_store.touch(files["b"])  # b used now: the newest
    monkeypatch.setenv("COLLOCATE_CACHE_MAX", "700")
    gone = nlp_store.evict(tmp_path, keep=(files["a"],))
    assert gone == [files["c"], files["d"]]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nlp-a.json", "nlp-a.so", "nlp-b.json", "nlp-b.so"]
    monkeypatch.setenv("COLLOCATE_CACHE_MAX", "none")
    assert nlp_store.evict(tmp_path) == []


def test_entries_that_fill_the_bound_exactly_all_stay(tmp_path, monkeypatch):
    """The bound is what may be used: 4 x 300 bytes under a bound of 1200 is within it; one byte
    less evicts the oldest entry alone."""
    files = _fake_entries(tmp_path, {"a": 300, "b": 300, "c": 300, "d": 300})
    monkeypatch.setenv("COLLOCATE_CACHE_MAX", "1200")
    assert nlp_store.evict(tmp_path) == []
    monkeypatch.setenv("COLLOCATE_CACHE_MAX", "1199")
    assert nlp_store.evict(tmp_path) == [files["a"]]


def test_a_compile_evicts_the_older_entries_down_to_the_bound(cache_dir, monkeypatch):
    """A real compile into a cache over its bound (1 byte: nothing else fits) deletes the older
    entries and keeps the one it wrote."""
    old = _fake_entries(cache_dir, {"old1": 4000, "old2": 4000})
    monkeypatch.setenv("COLLOCATE_CACHE_MAX", "1")
    assert planner.solve(PENDULUM).ok
    assert not any(p.exists() for p in old.values())
    assert len(nlp_store.entries(cache_dir)) == 1  # the last compile's own entry


def test_loading_an_entry_marks_it_used(compiled_entry, cache_dir):
    cache_dir.mkdir()
    entry = cache_dir / compiled_entry.name
    shutil.copy(compiled_entry, entry)
    shutil.copy(compiled_entry.with_suffix(".json"), entry.with_suffix(".json"))
    os.utime(entry, (1_000, 1_000))
    assert planner.solve(PENDULUM).ok and _source_of(PENDULUM) == "disk"
    assert entry.stat().st_mtime > 1_000_000  # now, not 1970


def test_a_background_compile_is_listed_while_it_runs(tmp_path, capsys, monkeypatch):
    import subprocess
    import sys

    monkeypatch.setenv("COLLOCATE_CACHE_DIR", str(tmp_path))
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        nlp_store.note_pending(tmp_path / "nlp-abc.so", worker.pid, "NLP of panda_p2p")
        nlp_store.note_pending(tmp_path / "nlp-done.so", worker.pid, "finished")
        (tmp_path / "nlp-done.so").write_bytes(b"lib")
        running = nlp_store.pending(tmp_path)
        assert [(r["entry"], r["what"], r["pid"]) for r in running] == [("nlp-abc.so", "NLP of panda_p2p", worker.pid)]
        args = build_parser().parse_args(["cache", "info"])
        assert args.func(args) == 0
        out = capsys.readouterr().out
        assert "pending: 1 background compile running" in out and "NLP of panda_p2p" in out
        assert "max_bytes: 536870912 (512 MiB, COLLOCATE_CACHE_MAX" in out
    finally:
        worker.kill()
        worker.wait()
    assert nlp_store.pending(tmp_path) == [] and not list(tmp_path.glob("pending-*"))
