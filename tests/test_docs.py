"""The generated docs cannot drift: docs/problem_reference.md is what its generator writes today,
and every field of the problem schema is in it.

The generator runs in a fresh process (as ``make docs`` runs it), so nothing a test registered in
this process (a model, a cost term) can leak into the text it is compared with.
"""

from __future__ import annotations

import difflib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "docs" / "problem_reference.md"
COMMAND = "python -m planner.problem.reference"


def _generated() -> str:
    proc = subprocess.run([sys.executable, "-m", "planner.problem.reference", "-o", "-"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_the_problem_reference_is_what_the_schema_and_the_registries_generate():
    generated = _generated()
    committed = REFERENCE.read_text(encoding="utf-8")
    diff = "".join(difflib.unified_diff(committed.splitlines(True), generated.splitlines(True),
                                        "docs/problem_reference.md (committed)", "generated", n=1))
    assert committed == generated, (f"docs/problem_reference.md is stale: regenerate it with `{COMMAND}` "
                                    f"(or `make docs`) and commit it.\n{diff[:4000]}")


def test_the_reference_lists_every_field_of_every_section_with_a_description():
    """Each property of the problem's JSON Schema, at every depth, is a row of its section's table,
    and no row has an empty description (a new field without ``Field(description=...)`` fails)."""
    from planner.problem import problem_json_schema

    schema = problem_json_schema()
    text = REFERENCE.read_text(encoding="utf-8")
    tables = {"Problem": schema, **schema["$defs"]}
    for name, definition in tables.items():
        anchor = "## Top level" if name == "Problem" else f'<a id="{name.lower()}"></a>'
        assert anchor in text, f"no section for {name}"
        section = text.split(anchor, 1)[1].split("\n## ", 2)[1 if name != "Problem" else 0]
        for field in definition["properties"]:
            rows = [line for line in section.splitlines() if line.startswith(f"| `{field}` |")]
            assert rows, f"{name}.{field} is missing from docs/problem_reference.md"
            assert rows[0].rstrip().rsplit("|", 2)[-2].strip(), f"{name}.{field} has no description"


def test_the_check_mode_names_the_command_that_rewrites_a_stale_file(tmp_path):
    stale = tmp_path / "reference.md"
    stale.write_text("# an old reference\n", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "planner.problem.reference", "--check", "-o", str(stale)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert COMMAND in proc.stderr and "stale" in proc.stderr
    assert stale.read_text(encoding="utf-8") == "# an old reference\n"
