"""A test plugin for the service's workers: every IPOPT iteration of a problem named ``slow-*`` sleeps.

Tests of deadlines need a solve that lasts long *by construction*: the pendulum swing-up at
N = 400 takes about 275 iterations on any machine, and with ``SLEEP`` s added to each iteration it
lasts at least 5.5 s on the fastest one, so a 1 s or 2 s deadline always cuts it short.  Problems
with other names are not slowed, so the instance's other tests are unaffected.

Loaded with ``collocate serve --plugin tests.service.slow_iterations`` (the repository root on PYTHONPATH).
"""

from __future__ import annotations

import time

import planner.nlp
import service.worker

SLEEP = 0.02  # s per IPOPT iteration of a slow-* problem
PREFIX = "slow-"

_slow = False
_eval = planner.nlp.compiled.DeadlineCallback.eval
_solve = service.worker.solve


def _eval_slowly(self, arg):
    if _slow:
        time.sleep(SLEEP)
    return _eval(self, arg)


def _solve_marked(problem, **kwargs):
    global _slow
    _slow = str(getattr(problem, "name", "")).startswith(PREFIX)
    try:
        return _solve(problem, **kwargs)
    finally:
        _slow = False


planner.nlp.compiled.DeadlineCallback.eval = _eval_slowly
service.worker.solve = _solve_marked
