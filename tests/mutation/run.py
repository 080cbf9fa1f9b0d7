"""Run mutmut on one target (a module or a few) at a time, on a deterministic sample of its mutants.

``make mutate MUTATE_MODULES="chain retiming"`` calls ``python tests/mutation/run.py chain retiming``.
The targets are the ``[tool.collocate.mutate.<name>]`` tables of pyproject.toml: the files to
mutate (``files``), the tests that may kill them (``tests``: pytest arguments), the sample
(``every``: mutants whose number ``n`` in ``...__mutmut_<n>`` satisfies ``n % every == 1``; 1
means all of them; ``functions``: optional globs of the dotted functions sampled, e.g.
``service.scheduler.Scheduler._expire``) and any further mutmut settings (``mutmut``, e.g.
``process_isolation``).
``[tool.mutmut]`` holds the settings every target shares.

Each target runs in its own scratch copy of the tree, ``mutants/<name>/`` (mutmut reads its
configuration only from the ``pyproject.toml`` of the directory it runs in, and puts its own
``mutants/`` there): the copy gets a ``[tool.mutmut]`` section for that target alone, so a target's
stats run and mutants see only its tests, and two targets never share results.  The sample's
mutant names are written to ``mutants/<name>/sample.txt`` (the same names for a "before" and an
"after" run as long as the mutated files are unchanged), then ``tests/mutation/report.py`` prints
the score of that sample and its survivors.

Options: ``--jobs J`` (mutmut's ``--max-children``, default 1), ``--every K`` (overrides the
target's sample), ``--keep`` (reuse an existing scratch copy and its results: only the
sampled mutants without a result run, e.g. after an interrupted run or with a larger ``--every``
whose sample is a subset), ``--ref REF`` (mutate the files of commit ``REF`` with
its own tests, in ``mutants/<name>@<REF>/``: the "before" of a session's new tests; the targets
are still this tree's), ``--names FILE`` (only the sampled mutants listed in FILE, e.g. the
survivors of a "before" run: tests added cannot un-kill a mutant of unchanged code, so the
"after" score is the before's kills plus these), ``--list`` (print the targets and stop).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MUTANT_NUMBER = re.compile(r"__mutmut_(\d+)$")
# The planted-fault bookkeeping test (each planted fault matches the code once) checks the tooling,
# not a behaviour: it must never be what kills a mutant.  ``--ignore`` keeps it out of a directory's
# collection; ``--deselect`` drops it even where a file or node id names it (pytest collects a file
# named on its command line despite ``--ignore``).  Every mutmut run and every planted fault's run
# gets both, whatever a target's tests select.
BOOKKEEPING = "tests/test_mutation_planted.py"
EXCLUDED = [f"--ignore={BOOKKEEPING}", f"--deselect={BOOKKEEPING}"]


def load_targets(pyproject: Path = ROOT / "pyproject.toml") -> tuple[dict, dict]:
    """``(shared [tool.mutmut] settings, {target name: its table})`` from pyproject.toml."""
    data = tomllib.loads(pyproject.read_text("utf-8"))
    tool = data.get("tool", {})
    return tool.get("mutmut", {}), tool.get("collocate", {}).get("mutate", {})


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a TOML value")


def mutmut_section(shared: dict, target: dict, tree: Path) -> str:
    """The ``[tool.mutmut]`` section of one target's scratch copy ``tree``."""
    settings = dict(shared)
    settings.update(target.get("mutmut", {}))
    settings["only_mutate"] = list(target["files"])
    # a test file that does not exist (yet: a "before" run of tests added later) is left out
    tests = [t for t in target["tests"] if not t.startswith("tests/") or (tree / t.split("::")[0]).exists()]
    settings["pytest_add_cli_args_test_selection"] = [t for t in tests if t.split("::")[0] != BOOKKEEPING]
    args = list(settings.get("pytest_add_cli_args", []))
    settings["pytest_add_cli_args"] = args + [a for a in EXCLUDED if a not in args]
    return "[tool.mutmut]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in settings.items())


def replace_mutmut_section(text: str, section: str) -> str:
    """pyproject.toml's text with its ``[tool.mutmut]`` table replaced by ``section``; the
    ``[tool.collocate.mutate.*]`` tables are dropped (mutmut does not read them)."""
    kept, skipping = [], False
    for line in text.splitlines(keepends=True):
        header = re.match(r"^\[([^\]]+)\]\s*$", line)
        if header:
            name = header.group(1).strip()
            skipping = name == "tool.mutmut" or name.startswith("tool.collocate.mutate")
        if not skipping:
            kept.append(line)
    return "".join(kept).rstrip("\n") + "\n\n" + section


def copy_tree(dest: Path, ref: str | None = None) -> None:
    """The working tree's files (tracked and untracked, not ignored) copied to ``dest``, or the
    files of the commit ``ref`` (e.g. ``main``, for a "before" run with its tests)."""
    if ref is not None:
        archive = subprocess.run(["git", "archive", ref], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
        return
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


GENERATE = """
from mutmut.__main__ import copy_also_copy_files, copy_src_dir, create_mutants, setup_source_paths
from mutmut.configuration import config
from mutmut.utils.file_utils import get_mutants_dir
import os
config(); os.makedirs(get_mutants_dir(), exist_ok=True)
copy_src_dir(); copy_also_copy_files(); setup_source_paths(); create_mutants(1)
"""


def all_mutants(workdir: Path) -> list[str]:
    """Generate the mutants of a scratch copy (mutmut's own generator) and return their names."""
    subprocess.run([sys.executable, "-c", GENERATE], cwd=workdir, check=True, env=_env())
    names = []
    for meta in sorted((workdir / "mutants").rglob("*.meta")):
        names.extend(json.loads(meta.read_text())["exit_code_by_key"])
    return sorted(names)


def function_of(name: str) -> str:
    """The dotted function a mutant is in: ``service.scheduler.xǁSchedulerǁ_expire__mutmut_3`` is
    ``service.scheduler.Scheduler._expire``, ``service.limits.x_check_limits__mutmut_5`` is
    ``service.limits.check_limits``."""
    base = MUTANT_NUMBER.sub("", name)
    module, _, func = base.rpartition(".")
    if func.startswith("xǁ"):
        cls, _, meth = func[2:].partition("ǁ")
        return f"{module}.{cls}.{meth}"
    return f"{module}.{func[2:] if func.startswith('x_') else func}"


def sample(names: list[str], every: int, functions: list[str] | None = None) -> list[str]:
    """The mutants numbered 1 mod ``every`` (all of them for ``every = 1``), of the functions
    matching one of the ``functions`` globs (all functions when ``None``)."""
    out = []
    for name in names:
        m = MUTANT_NUMBER.search(name)
        if not m or (every != 1 and int(m.group(1)) % every != 1):
            continue
        if functions is None or any(fnmatch.fnmatchcase(function_of(name), f) for f in functions):
            out.append(name)
    return out


def judged(workdir: Path) -> set[str]:
    """The mutants of a scratch copy that already have a result (anything but "not checked")."""
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=workdir, env=_env(),
                         capture_output=True, text=True).stdout
    return {name.strip() for name, _, status in (line.rpartition(":") for line in out.splitlines())
            if name.strip() and status.strip() != "not checked"}


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(COLLOCATE_COLD_CACHES="1", CI="true")
    return env


def run_target(name: str, shared: dict, target: dict, *, jobs: int, every: int | None, keep: bool,
               ref: str | None = None, names: set[str] | None = None) -> int:
    workdir = ROOT / "mutants" / (name if ref is None else f"{name}@{ref}")
    if workdir.exists() and not keep:
        shutil.rmtree(workdir)
    if not workdir.exists():
        workdir.mkdir(parents=True)
        copy_tree(workdir, ref)
        text = (workdir / "pyproject.toml").read_text("utf-8")
        (workdir / "pyproject.toml").write_text(replace_mutmut_section(text, mutmut_section(shared, target, workdir)))
    chosen = sample(all_mutants(workdir), every or int(target.get("every", 1)), target.get("functions"))
    if names is not None:
        chosen = [n for n in chosen if n in names]
    (workdir / "sample.txt").write_text("".join(n + "\n" for n in chosen))
    print(f"== {name}: {len(chosen)} mutants sampled of {', '.join(target['files'])}", flush=True)
    done = judged(workdir) if keep else set()
    todo = [n for n in chosen if n not in done]
    if todo:
        subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *todo],
                       cwd=workdir, env=_env())
    report = subprocess.run([sys.executable, str(ROOT / "tests" / "mutation" / "report.py"), "sample.txt"],
                            cwd=workdir, env=_env())
    return report.returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", help="target names ([tool.collocate.mutate.<name>])")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--every", type=int, default=None)
    parser.add_argument("--keep", action="store_true")
    parser.add_argument("--names", type=Path, default=None,
                        help="a file of mutant names: run only the sampled ones listed (e.g. a before run's survivors)")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--ref", default=None, help="mutate this commit's tree with its tests (a 'before' run)")
    args = parser.parse_args(argv)
    shared, targets = load_targets()
    if args.list or not args.targets:
        for name, target in targets.items():
            print(f"{name:14s} every {target.get('every', 1)}: {', '.join(target['files'])}")
        return 0
    unknown = [t for t in args.targets if t not in targets]
    if unknown:
        parser.error(f"unknown target(s) {', '.join(unknown)}; known: {', '.join(targets)}")
    status = 0
    for name in args.targets:
        status |= run_target(name, shared, targets[name], jobs=args.jobs, every=args.every, keep=args.keep,
                             ref=args.ref, names=set(args.names.read_text().split()) if args.names else None)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
