"""Mutation score per module and the surviving mutants, from mutmut's results in the current directory
(run by ``tests/mutation/run.py`` in each target's scratch copy, ``mutants/<target>/``).

Score = killed / (killed + survived + timed out + no tests): a mutant no selected test reaches
survives too.  ``python tests/mutation/report.py NAMES_FILE`` restricts the report to the mutants
listed in that file (one name a line): the driver passes its ``sample.txt``.
"""

from __future__ import annotations

import subprocess
import sys
from collections import Counter, defaultdict


def main() -> int:
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], capture_output=True, text=True)
    only = set(open(sys.argv[1]).read().split()) if len(sys.argv) > 1 else None
    per: dict[str, Counter] = defaultdict(Counter)
    survivors: list[str] = []
    for line in out.stdout.splitlines():
        if ":" not in line:
            continue
        name, status = (part.strip() for part in line.rsplit(":", 1))
        if only is not None and name not in only:
            continue
        module = name.split(".x_")[0].split(".xǁ")[0]
        per[module][status] += 1
        if status == "survived":
            survivors.append(name)
    print(f"{'module':40s} {'killed':>7s} {'survived':>9s} {'timeout':>8s} {'no tests':>9s} {'unchecked':>10s} {'score':>7s}")
    for module in sorted(per):
        c = per[module]
        judged = c["killed"] + c["survived"] + c["timeout"] + c["no tests"]
        score = f"{100 * c['killed'] / judged:6.1f}%" if judged else "     -"
        print(f"{module:40s} {c['killed']:7d} {c['survived']:9d} {c['timeout']:8d} {c['no tests']:9d} "
              f"{c['not checked']:10d} {score:>7s}")
    print(f"\n{len(survivors)} surviving mutants reached by a test (see them with `mutmut show NAME`):")
    for name in survivors:
        print("  ", name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
