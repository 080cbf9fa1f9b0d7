"""The mutation-testing targets of pyproject.toml name real files and tests, and the driver's
sample and generated configuration are what docs/testing.md says (``make mutate`` is not in CI,
so a renamed test file or module would otherwise go unnoticed until the next run)."""

import glob
import subprocess
import sys
import tomllib

import pytest

from tests.mutation.run import BOOKKEEPING, EXCLUDED, ROOT, function_of, load_targets, mutmut_section, replace_mutmut_section, sample

SHARED, TARGETS = load_targets()


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_every_target_mutates_existing_files_with_existing_tests(name):
    target = TARGETS[name]
    for pattern in target["files"]:
        assert glob.glob(str(ROOT / pattern)), f"{name}: {pattern} matches no file"
    for arg in target["tests"]:
        if arg.startswith("tests/"):
            assert (ROOT / arg.split("::")[0]).is_file(), f"{name}: {arg} does not exist"


def test_a_mutant_name_maps_to_its_dotted_function():
    assert function_of("service.scheduler.xǁSchedulerǁ_expire__mutmut_3") == "service.scheduler.Scheduler._expire"
    assert function_of("service.limits.x_check_limits__mutmut_25") == "service.limits.check_limits"
    assert function_of("planner.retiming.common.x__lobatto__mutmut_1") == "planner.retiming.common._lobatto"


def test_the_sample_is_the_mutants_numbered_1_mod_every_of_the_chosen_functions():
    names = [f"m.x_f__mutmut_{n}" for n in range(1, 30)] + [f"m.x_g__mutmut_{n}" for n in range(1, 30)]
    assert sample(names, 12) == ["m.x_f__mutmut_1", "m.x_f__mutmut_13", "m.x_f__mutmut_25",
                                 "m.x_g__mutmut_1", "m.x_g__mutmut_13", "m.x_g__mutmut_25"]
    assert sample(names, 12, ["m.g"]) == ["m.x_g__mutmut_1", "m.x_g__mutmut_13", "m.x_g__mutmut_25"]
    assert sample(names, 1) == names


def test_a_targets_scratch_configuration_replaces_only_the_mutmut_section(tmp_path):
    text = (ROOT / "pyproject.toml").read_text("utf-8")
    out = tomllib.loads(replace_mutmut_section(text, mutmut_section(SHARED, TARGETS["chain"], ROOT)))
    assert out["tool"]["mutmut"]["only_mutate"] == ["planner/dynamics/chain.py"]
    assert out["tool"]["mutmut"]["pytest_add_cli_args_test_selection"] == TARGETS["chain"]["tests"]
    assert out["tool"]["mutmut"]["source_paths"] == SHARED["source_paths"]
    assert "collocate" not in out["tool"] and out["tool"]["pytest"] == tomllib.loads(text)["tool"]["pytest"]
    assert out["project"] == tomllib.loads(text)["project"]


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_no_targets_run_can_select_the_planted_fault_bookkeeping_test(name):
    """Issue 30 item 4: a kill counts only when a behaviour test fails.  Every target's mutmut
    arguments exclude the bookkeeping test, and a selection naming it loses it."""
    named = dict(TARGETS[name], tests=[*TARGETS[name]["tests"], BOOKKEEPING])
    settings = tomllib.loads(mutmut_section(SHARED, named, ROOT))["tool"]["mutmut"]
    assert set(EXCLUDED) <= set(settings["pytest_add_cli_args"])
    assert BOOKKEEPING not in settings["pytest_add_cli_args_test_selection"]


def test_the_exclusion_drops_the_bookkeeping_test_even_where_a_node_id_names_it():
    """pytest collects a file named on its command line despite ``--ignore``: ``--deselect`` is
    what keeps mutmut's per-test runs (node ids from its stats run) from reaching it."""
    node = f"{BOOKKEEPING}::test_every_planted_fault_has_a_unique_id"
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                          *EXCLUDED, node, "tests/test_mutation_config.py"], cwd=ROOT, capture_output=True, text=True)
    collected = [line for line in out.stdout.splitlines() if "::" in line]
    assert out.returncode == 0 and collected, out.stdout + out.stderr
    assert not any(line.startswith(BOOKKEEPING) for line in collected)
