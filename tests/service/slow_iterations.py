"""A test plugin for the service's workers: work that lasts long *by construction*, by problem name.

- ``slow-*``: every IPOPT iteration sleeps ``SLEEP`` s.  The pendulum swing-up at N = 400 takes
  about 275 iterations on any machine, so with 20 ms added to each it lasts at least 5.5 s on the
  fastest one, and a 1 s or 2 s deadline always cuts it short.
- ``stalled-*``: the job sleeps ``STALL`` s before it solves: a worker busy outside IPOPT (where
  the deadline callback cannot stop it, as in a long NLP build) for longer than any test's budget
  and grace, so the scheduler must answer for it and kill it.
- ``held-*``: the job waits until the file named by the problem's ``description`` exists (at most
  ``HOLD`` s), then solves: a solve (or one start of a fan-out) that is still running at whatever
  instant the test looks, until the test releases it.  Start ``k`` of a fan-out is also released
  alone by the file ``<description>.<k>`` (the others stay held).

Problems with other names are not touched, so the instance's other tests are unaffected.  The
hook is the worker's job (``service.worker.solve_job``, resolved after the plugins are imported),
so a whole solve, a fanned-out start and a gather are all covered.

Loaded with ``collocate serve --plugin tests.service.slow_iterations`` (the repository root on
PYTHONPATH, or the current directory), or ``WorkerPool(..., plugins=("tests.service.slow_iterations",))``.
"""

from __future__ import annotations

import os
import time

import planner.nlp
import service.worker

SLEEP = 0.02  # s per IPOPT iteration of a slow-* problem
STALL = 60.0  # s a stalled-* job sleeps before it solves
HOLD = 120.0  # s at most a held-* job waits for its release file
PREFIX, STALLED, HELD = "slow-", "stalled-", "held-"

_slow = False
_eval = planner.nlp.compiled.DeadlineCallback.eval
_solve_job = service.worker.solve_job


def _eval_slowly(self, arg):
    if _slow:
        time.sleep(SLEEP)
    return _eval(self, arg)


def _wait_for_release(*paths: str) -> None:
    """Until any of ``paths`` exists (at most HOLD s)."""
    end = time.monotonic() + HOLD
    while not any(os.path.exists(p) for p in paths) and time.monotonic() < end:
        time.sleep(0.01)


def _job_marked(job):
    global _slow
    problem = getattr(job, "problem", None)
    name = str(getattr(problem, "name", "") or "")
    _slow = name.startswith(PREFIX)
    try:
        if name.startswith(STALLED):
            time.sleep(STALL)
        elif name.startswith(HELD):
            release, start = str(problem.description), getattr(job, "start", None)
            _wait_for_release(release, *([] if start is None else [f"{release}.{start}"]))
        return _solve_job(job)
    finally:
        _slow = False


planner.nlp.compiled.DeadlineCallback.eval = _eval_slowly
service.worker.solve_job = _job_marked
