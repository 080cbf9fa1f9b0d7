"""How many threads the BLAS under IPOPT's linear solver runs: one unless told otherwise.

CasADi's IPOPT factorizes with MUMPS on CasADi's own OpenBLAS (a library of its own, not
numpy's), which starts one thread per core. Measured on 2 cores, in fresh processes, cache warm
(docs/engineering/performance.md, "Kept"), on the Drake pendulum, cart-pole and acrobot, the UR5,
the pendubot and the cart-pole at N = 1600: the second thread bought no wall time, and on the
large factorizations it cost 12-44 % more CPU time, mostly as system time (the thread spinning).
A second solve on the same cores pays for that CPU: the service's other worker, a batch's other
job, the controller the answer is for.

- ``$COLLOCATE_BLAS_THREADS``: the number of threads (a positive integer; default 1).
- Unset while ``$OPENBLAS_NUM_THREADS`` or ``$OMP_NUM_THREADS`` is set: OpenBLAS' own reading of
  those is left alone.

:func:`apply` runs once, when :mod:`planner.nlp` is imported (every process that solves imports
it before its first IPOPT call: the CLI, the service's workers, the tests).
"""

from __future__ import annotations

import ctypes
import os
import warnings
from pathlib import Path

import casadi as ca

ENV = "COLLOCATE_BLAS_THREADS"
DEFAULT = 1
_LIBRARY = "libcasadi-tp-openblas.so.0"  # the OpenBLAS that CasADi's MUMPS links


def requested() -> int | None:
    """The thread count to set, or ``None`` (leave OpenBLAS' own choice)."""
    raw = os.environ.get(ENV)
    if raw is None:
        if os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS"):
            return None
        return DEFAULT
    try:
        n = int(raw.strip())
    except ValueError:
        n = 0
    if n < 1:
        warnings.warn(f"{ENV}={raw!r} is not a positive integer; using {DEFAULT}", stacklevel=2)
        return DEFAULT
    return n


def _openblas() -> ctypes.CDLL | None:
    """CasADi's OpenBLAS (the same loaded instance MUMPS uses), or ``None`` where this CasADi has none."""
    path = Path(ca.__file__).parent / _LIBRARY
    if not path.exists():
        return None
    try:
        lib = ctypes.CDLL(str(path))
    except OSError:
        return None
    return lib if hasattr(lib, "openblas_set_num_threads") and hasattr(lib, "openblas_get_num_threads") else None


def apply() -> int | None:
    """Set CasADi's OpenBLAS to :func:`requested` threads (where a count is requested); the count
    it then runs, or ``None`` where this CasADi has no such library."""
    n = requested()
    lib = _openblas()
    if lib is None:
        return None
    if n is not None:
        lib.openblas_set_num_threads(ctypes.c_int(n))
    return int(lib.openblas_get_num_threads())
