"""Shared test configuration: hypothesis settings profiles.

``HYPOTHESIS_PROFILE`` picks the profile (default ``dev``):

- ``dev``: modest example counts for quick local runs;
- ``ci``: 10,000 examples for the property tests that take their example count from the
  profile (the guard's; tests with an explicit ``@settings(max_examples=...)`` keep theirs).
"""

from __future__ import annotations

import os

import pytest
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


def _soak_modules(items) -> list:
    """The collected test modules that run a background soak (``start_soak_in_background``)."""
    modules = []
    for item in items:
        module = getattr(item, "module", None)
        if hasattr(module, "start_soak_in_background") and module not in modules:
            modules.append(module)
    return modules


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items) -> None:
    """The tests of a background soak run last, so the soak has the whole session to run."""
    modules = _soak_modules(items)
    if modules:
        items[:] = ([i for i in items if getattr(i, "module", None) not in modules]
                    + [i for i in items if getattr(i, "module", None) in modules])


def pytest_collection_finish(session) -> None:
    """Start the selected background soaks as soon as collection ends."""
    if session.config.option.collectonly:
        return
    for module in _soak_modules(session.items):
        module.start_soak_in_background()


def pytest_sessionfinish(session) -> None:
    """End a background soak whose tests did not wait for it (a failure, -x, Ctrl-C)."""
    for module in _soak_modules(session.items):
        module.stop_soak_in_background()
