"""The cache key of a compiled NLP, part by part: every part of :class:`planner.nlp.key.StructureKey`
and of the disk entry's name (:func:`planner.nlp.builder.entry_of`) must change the name when it
changes, and nothing that enters as a bound or a parameter may.

A key that loses a part makes two structures share one compiled NLP: the second problem is solved
with the first one's graph (wrong sizes at best, a silently wrong NLP at worst).  A key that keeps a
value that is only a bound recompiles for nothing.  Table-driven: one row per part, each row a
change of one problem field (or of the key itself, for parts no problem field reaches)."""

from __future__ import annotations

import copy
import dataclasses

import casadi as ca
import pytest

from planner.nlp import builder as nlp_builder, store as nlp_store
from planner.nlp.key import QAMD_FROM, StructureKey, scheme_of, structure_key, uniform_only, variables_per_interval
from planner.problem import bind

BASE = {"name": "key_base", "model": {"name": "arm2"},
        "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]}, "final": {"q": [0.5, -0.4], "qd": [0.0, 0.0]},
        "horizon": {"T": 1.0}, "limits": {"tau_max": [50.0, 50.0]}, "cost": {"effort": 1.0},
        "transcription": {"method": "hermite_simpson", "N": 10}}


def _with(changes: dict) -> dict:
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        *path, last = dotted.split(".")
        node = data
        for part in path:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return data


def _key(data: dict, mesh: bool = False) -> tuple[StructureKey, object, object]:
    bound = bind(data)
    scheme = scheme_of(bound)
    return structure_key(bound, scheme, mesh)[0], bound, scheme


def _differing(a: StructureKey, b: StructureKey) -> set[str]:
    return {f.name for f in dataclasses.fields(StructureKey) if getattr(a, f.name) != getattr(b, f.name)}


# (the part that must change, the problem fields changed); together they reach every field of
# StructureKey that a problem sets (test_every_key_field_has_a_row checks that)
PARTS = [
    ("model", {"model.name": "acrobot", "limits.tau_max": [50.0]}),   # acrobot: one actuator
    ("scheme", {"transcription.method": "trapezoidal"}),
    ("scheme", {"transcription.method": "radau", "transcription.degree": 3}),
    ("scheme", {"transcription.method": "radau", "transcription.degree": 5}),  # not get_scheme's default degree
    ("N", {"transcription.N": 11}),
    ("dynamics", {"transcription.dynamics": "explicit"}),  # arm2's default is implicit
    ("q_limited", {"limits.q_max": [3.0, 3.0]}),
    ("qd_limited", {"limits.qd_max": [5.0, 5.0]}),
    ("qdd_limited", {"limits.qdd_max": [20.0, 20.0]}),
    ("tau_limited", {"limits.tau_max": None}),
    ("options", {"solver.tol": 1e-9}),
    ("options", {"solver.max_iter": 777}),
    ("options", {"solver.print_level": 3}),
    ("compressed", {"transcription.variant": "compressed"}),
    ("extras", {"limits.jerk_max": [100.0, 100.0]}),
    ("cost_terms", {"cost.jerk": 1.0}),  # effort, time, velocity, acceleration, torque_rate are always in
]

# values that enter the NLP as bounds or parameters: the same compiled NLP serves them
SAME = [
    {"initial.q": [0.3, -0.2]},
    {"final.q": [1.0, 1.0], "final.qd": [0.1, 0.0]},
    {"horizon.T": 2.5},
    {"limits.tau_max": [60.0, 10.0]},
    {"limits.qd_max": [5.0, 5.0]},  # vs the same family with other values (compared to its own row)
    {"cost.effort": 3.0},
    {"model.params": {"m1": 2.0}},
    {"name": "another_name"},
]


@pytest.mark.parametrize("part, changes", PARTS, ids=[f"{p}-{'+'.join(c)}" for p, c in PARTS])
def test_each_key_part_changes_the_key_its_digest_and_the_disk_entry(part, changes, tmp_path):
    """Rules out a key (or digest, or entry name) that has lost this part: two structures would
    share one compiled NLP."""
    base, base_bound, base_scheme = _key(BASE)
    other, bound, scheme = _key(_with(changes))
    assert part in _differing(base, other), _differing(base, other)
    assert base != other
    assert base.digest() != other.digest()
    assert (nlp_builder.entry_of(base, base_bound.model, base_scheme, tmp_path)
            != nlp_builder.entry_of(other, bound.model, scheme, tmp_path))


def test_a_radau_problems_scheme_has_its_own_degree():
    for degree in (1, 3, 5, 9):
        _, bound, scheme = _key(_with({"transcription.method": "radau", "transcription.degree": degree}))
        assert scheme.name == f"radau{degree}" and scheme.n_points == degree


def test_a_via_point_pins_mesh_points_and_refines_on_the_mesh_structure():
    """Via-points hold mesh points of a refined mesh (planner.nlp.key.mesh_pins) instead of keeping
    it uniform, so ``mesh=True`` is a structure of its own; the pins are where N's rows need them."""
    from planner.nlp.key import mesh_pins
    fixed = _with({"waypoints": [{"t": 0.43, "q": [0.2, -0.1]}]})  # position 4.3 of N = 10: interval 4
    free = _with({"waypoints": [{"t": "free", "q": [0.2, -0.1]}]})  # the middle mesh point
    for data in (fixed, free):
        assert uniform_only(bind(data)) is None
        assert _key(data, mesh=True)[0].mesh and _key(data, mesh=True)[0] != _key(data)[0]
    assert mesh_pins(bind(BASE)) is None
    assert mesh_pins(bind(fixed))(20, 10) == [(0, 0.0), (8, 0.4), (9, 0.45), (20, 1.0)]  # 0.43 s: interval 8 of 20
    assert mesh_pins(bind(free))(20, 10) == [(0, 0.0), (10, 0.5), (20, 1.0)]
    odd = _with({"transcription.N": 11, "waypoints": [{"t": "free", "q": [0.2, -0.1]}]})
    assert mesh_pins(bind(odd))(30, 11) == [(0, 0.0), (15, 5 / 11), (30, 1.0)]  # knot 5 of the own 11 intervals


def test_mesh_is_a_key_part():
    """A refinement round's NLP (the interval fractions as parameters) is another structure than
    the uniform mesh's, and only where the mesh may be non-uniform."""
    uniform, bound, scheme = _key(BASE)
    refined, _, _ = _key(BASE, mesh=True)
    assert _differing(uniform, refined) == {"mesh"}
    assert uniform.digest() != refined.digest()
    assert nlp_builder.entry_of(uniform, bound.model, scheme) != nlp_builder.entry_of(refined, bound.model, scheme)


@pytest.mark.parametrize("field", ["solver", "model", "scheme", "N", "dynamics", "q_limited", "qd_limited",
                                   "qdd_limited", "tau_limited", "options", "compressed", "extras", "cost_terms",
                                   "mesh"])
def test_every_field_of_the_key_enters_its_digest_and_entry_name(field, tmp_path):
    """The key replaced in one field alone (including ``solver``, which no problem can change
    today): its digest and the disk entry's name change.  Rules out a field left out of the
    key's repr or of the digest."""
    key, bound, scheme = _key(BASE)
    value = getattr(key, field)
    changed = {bool: lambda v: not v, int: lambda v: v + 1, str: lambda v: v + "x",
               tuple: lambda v: (*v, "jerk" if field == "cost_terms" else ("extra-part", 1))}[type(value)](value)
    other = dataclasses.replace(key, **{field: changed})
    assert other != key and other.digest() != key.digest()
    assert nlp_builder.entry_of(other, bound.model, scheme, tmp_path) != nlp_builder.entry_of(key, bound.model,
                                                                                              scheme, tmp_path)


def test_every_key_field_has_a_row():
    reached = {part for part, _ in PARTS} | {"mesh", "solver"}
    assert reached == {f.name for f in dataclasses.fields(StructureKey)}


@pytest.mark.parametrize("changes", SAME, ids=["+".join(c) for c in SAME])
def test_values_that_are_bounds_or_parameters_keep_the_key_and_the_entry(changes, tmp_path):
    """Rules out a key that holds a value the NLP takes as a bound or a parameter (every new
    target, limit value or weight would compile a new NLP)."""
    reference = _with({"limits.qd_max": [1.0, 1.0]}) if "limits.qd_max" in changes else BASE
    base, base_bound, scheme = _key(reference)
    other, bound, other_scheme = _key(_with(changes))
    assert other == base and other.digest() == base.digest()
    assert (nlp_builder.entry_of(other, bound.model, other_scheme, tmp_path)
            == nlp_builder.entry_of(base, base_bound.model, scheme, tmp_path))


# --- the disk entry's name: every part of store.digest and of entry_of ----------------------------

def _patch_point_function(monkeypatch):
    original = nlp_builder.point_function

    def other_point(key, model):
        f = original(key, model)
        x = ca.SX.sym("x", 1)
        return ca.Function("point", [x], [2 * x]) if f is not None else f

    monkeypatch.setattr(nlp_builder, "point_function", other_point)


ENTRY_PARTS = {
    "format": lambda mp: mp.setattr(nlp_store, "FORMAT", nlp_store.FORMAT + 1),
    "casadi version": lambda mp: mp.setattr(ca, "__version__", ca.__version__ + ".other"),
    "compiler": lambda mp: mp.setattr(nlp_store, "COMPILER", nlp_store.COMPILER + "-other"),
    "flags": lambda mp: mp.setattr(nlp_store, "CFLAGS", (*nlp_store.CFLAGS, "-O3")),
    "source digest": lambda mp: mp.setattr(nlp_builder, "SOURCE_DIGEST", "0" * 64),
    "point function": _patch_point_function,
}


@pytest.mark.parametrize("part", sorted(ENTRY_PARTS))
def test_each_part_of_the_entry_name_changes_it(part, monkeypatch, tmp_path):
    """The name of a disk entry hashes the store's format, CasADi's version, the compiler and its
    flags, the key, the scheme's points, the serialized per-point function and the graph code's
    digest: each one changed alone gives another name.  Rules out a stale library loaded after a
    CasADi upgrade, a flag change, a code change or a model whose dynamics changed."""
    key, bound, scheme = _key(BASE)
    before = nlp_builder.entry_of(key, bound.model, scheme, tmp_path)
    ENTRY_PARTS[part](monkeypatch)
    after = nlp_builder.entry_of(key, bound.model, scheme, tmp_path)
    assert after != before and after.parent == before.parent


def test_the_scheme_points_are_a_part_of_the_entry_name(tmp_path):
    key, bound, scheme = _key(BASE)
    moved = dataclasses.replace(scheme, points=(*scheme.points[:-2], scheme.points[-2] * 0.999, scheme.points[-1]))
    assert (nlp_builder.entry_of(key, bound.model, moved, tmp_path)
            != nlp_builder.entry_of(key, bound.model, scheme, tmp_path))


def test_the_entry_name_is_a_stable_function_of_its_parts(tmp_path):
    """The same parts give the same name in another call and another directory (only the folder
    differs), with the nlp prefix and the library suffix; store.digest is order-sensitive and
    separates its parts (``"ab", "c"`` is not ``"a", "bc"``)."""
    key, bound, scheme = _key(BASE)
    a = nlp_builder.entry_of(key, bound.model, scheme, tmp_path / "one")
    b = nlp_builder.entry_of(*_key(BASE)[0:1], bound.model, scheme, tmp_path / "two")
    assert a.name == b.name and a.parent == tmp_path / "one" and b.parent == tmp_path / "two"
    assert a.name.startswith("nlp-") and a.name.endswith(".so") and len(a.name) == len("nlp-.so") + 32
    assert nlp_store.digest("ab", "c") != nlp_store.digest("a", "bc")
    assert nlp_store.digest("a", "b") != nlp_store.digest("b", "a")
    assert nlp_store.digest("a", "b") == nlp_store.digest("a", "b")
    assert nlp_store.entry_path("abc", tmp_path, prefix="fns") == tmp_path / "fns-abc.so"


def test_a_large_nlp_is_ordered_by_qamd_and_a_small_one_by_mumpss_own_choice():
    """arm2 on Hermite–Simpson with implicit dynamics adds 2 * 4 states and 3 * (2 + 2) efforts and
    accelerations an interval: 20 in all. The ordering option joins the key's options from
    QAMD_FROM variables on (N = 250 here), so a small NLP keeps its key and its cached library."""
    def opts(N):
        bound = bind(_with({"transcription.N": N, "transcription.dynamics": "implicit"}))
        per = variables_per_interval(bound, scheme_of(bound))
        return per, dict(structure_key(bound, scheme_of(bound))[0].options)

    per, small = opts(QAMD_FROM // 20 - 1)
    assert per == 20
    assert "ipopt.mumps_pivot_order" not in small
    _, large = opts(QAMD_FROM // 20)
    assert large["ipopt.mumps_pivot_order"] == 6
    assert {k: v for k, v in large.items() if k != "ipopt.mumps_pivot_order"} == small
