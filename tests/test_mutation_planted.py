"""The hand-planted faults of tests/mutation/planted.py still match the code and name real tests
(the script is not in CI, so an edited line or a renamed test would otherwise go unnoticed until
its next run, which would report the fault STALE or find no test)."""

from __future__ import annotations

import pytest

from tests.mutation.planted import FAULTS
from tests.mutation.run import ROOT


def test_every_planted_fault_has_a_unique_id():
    ids = [f.id for f in FAULTS]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize("fault", FAULTS, ids=lambda f: f.id)
def test_each_planted_fault_replaces_exactly_one_place_and_names_existing_tests(fault):
    text = (ROOT / fault.file).read_text("utf-8")
    assert text.count(fault.old) == 1, f"{fault.id}: {fault.old!r} occurs {text.count(fault.old)} times in {fault.file}"
    assert fault.new != fault.old
    for arg in fault.tests:
        path, _, name = arg.partition("::")
        assert (ROOT / path).is_file(), f"{fault.id}: {path} does not exist"
        if name:
            assert f"def {name.split('[')[0]}(" in (ROOT / path).read_text("utf-8"), f"{fault.id}: no test {name}"
