"""Run every benchmark: ``python -m bench`` (``make bench``); each writes bench/results/<name>.md."""

import importlib
import pkgutil
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    for name in names:
        print(f"\n=== bench.{name}", flush=True)
        module = importlib.import_module(f"bench.{name}")
        sys.argv = [name]
        module.main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
