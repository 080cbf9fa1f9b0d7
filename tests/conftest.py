"""Test-wide settings.

Property-based tests explore new random cases on every local run; under CI (``CI=true``) they
replay a fixed, derandomized set, so a CI result can be reproduced.
"""

import atexit
import os
import shutil
import tempfile

from hypothesis import settings

# tests/mutation/ is the mutation-testing tooling (``make mutate``, ``make mutate-planted``), not tests:
# never collected, so a ``test_*`` helper there cannot run in the suite.
collect_ignore = ["mutation"]

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
    settings.load_profile("ci")

# The disk cache of compiled NLPs (planner.nlp.store): never the user's home directory in tests, and
# in-memory SX builds by default (a C compile costs about a second a structure); the cache tests
# turn compilation on for themselves.  Set before any test starts, so spawned workers inherit it.
_CACHE_DIR = tempfile.mkdtemp(prefix="collocate-test-cache-")
os.environ["COLLOCATE_CACHE_DIR"] = _CACHE_DIR
os.environ.setdefault("COLLOCATE_COMPILE", "off")
os.environ.setdefault("COLLOCATE_CFLAGS", "-O0")  # the cache tests' compiles: a faster compiler, the same machinery
atexit.register(shutil.rmtree, _CACHE_DIR, ignore_errors=True)

if os.environ.get("COLLOCATE_COLD_CACHES"):
    # Mutation testing (``make mutate``) forks every mutant's run from one process that has already
    # run the suite: compiled NLPs, models, schemes and integrators cached there would hide the
    # mutated code.  Start every test from cold caches instead.
    import pytest

    @pytest.fixture(autouse=True)
    def _cold_caches():
        from planner.collocation import estimate
        from planner.verify import integrators as verify_integrators
        from planner.dynamics import kinematics, models, urdf
        from planner.nlp.compiled import CACHE
        from planner.terms.task_space import obstacles, spec
        from planner.transcription import HERMITE_SIMPSON, TRAPEZOIDAL, radau

        CACHE.clear()
        models._compile.cache_clear()
        with urdf._CACHE_LOCK:  # parsed URDF robots and their compiled chains, by text
            urdf._CACHE.clear()
        for cached in (kinematics._pose_function, kinematics._stick_function, obstacles._ends_function,
                       obstacles._obstacle_function, estimate._gauss, spec.code_digest):
            cached.cache_clear()
        radau.cache_clear()
        for cached in (verify_integrators._interval_rhs, verify_integrators._rk4_step, verify_integrators._interval_integrator, verify_integrators._mapped):
            cached.cache_clear()
        verify_integrators._libraries.clear()
        HERMITE_SIMPSON._cache.clear()
        TRAPEZOIDAL._cache.clear()
        yield
