"""Test-wide settings.

Property-based tests explore new random cases on every local run; under CI (``CI=true``) they
replay a fixed, derandomized set, so a CI result can be reproduced.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
    settings.load_profile("ci")
