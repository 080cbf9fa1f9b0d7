"""The threads of CasADi's OpenBLAS (planner.nlp.blas): one after ``import planner`` unless the
environment says otherwise, and a bad value is named and replaced, never a crash.

The count is read back from the library in a fresh interpreter, because it is set once, when
:mod:`planner.nlp` is imported."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from planner.nlp import blas

_READ = ("import planner\n"
         "from planner.nlp import blas\n"
         "print(blas._openblas().openblas_get_num_threads())\n")
_READ_ALONE = ("import ctypes, pathlib, casadi\n"  # OpenBLAS without planner: its own choice
               f"lib = ctypes.CDLL(str(pathlib.Path(casadi.__file__).parent / {blas._LIBRARY!r}))\n"
               "print(lib.openblas_get_num_threads())\n")

needs_library = pytest.mark.skipif(blas._openblas() is None, reason="this CasADi has no OpenBLAS of its own")


def _threads_after_import(script: str = _READ, **env: str) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items()
             if k not in (blas.ENV, "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    return subprocess.run([sys.executable, "-c", script], env=dict(clean, **env), capture_output=True, text=True,
                          timeout=120)


@needs_library
@pytest.mark.parametrize("env, expected", [({}, 1), ({blas.ENV: "3"}, 3), ({blas.ENV: " 2 "}, 2)])
def test_the_count_after_import(env, expected):
    out = _threads_after_import(**env)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) == expected


@needs_library
def test_openblas_own_variable_is_left_to_openblas():
    """OpenBLAS caps its variable at the machine's cores, so the truth is OpenBLAS' reading without planner."""
    own = _threads_after_import(_READ_ALONE, OPENBLAS_NUM_THREADS="2")
    out = _threads_after_import(OPENBLAS_NUM_THREADS="2")
    assert out.returncode == 0 and own.returncode == 0, out.stderr + own.stderr
    assert int(out.stdout.strip()) == int(own.stdout.strip())


@pytest.mark.parametrize("raw", ["0", "-2", "two", ""])
def test_a_bad_value_is_named_and_replaced_by_one(monkeypatch, raw):
    monkeypatch.setenv(blas.ENV, raw)
    with pytest.warns(UserWarning, match=blas.ENV):
        assert blas.requested() == blas.DEFAULT == 1


def test_requested(monkeypatch):
    for name in (blas.ENV, "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    assert blas.requested() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert blas.requested() is None
    monkeypatch.setenv(blas.ENV, "4")
    assert blas.requested() == 4  # ours wins over the generic ones
