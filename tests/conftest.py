"""Shared test configuration: hypothesis settings profiles.

``HYPOTHESIS_PROFILE`` picks the profile (default ``dev``):

- ``dev``: modest example counts for quick local runs;
- ``ci``: 10,000 examples for the property tests that take their example count from the
  profile (the guard's; tests with an explicit ``@settings(max_examples=...)`` keep theirs).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("dev", max_examples=200, deadline=None)
settings.register_profile(
    "ci",
    max_examples=10_000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    print_blob=True,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
