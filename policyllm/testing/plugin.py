"""pytest plugin (entry point ``pytest11``): the ``policyllm_fuzz`` fixture.

``policyllm_fuzz(profile, n=200, **options)`` runs :func:`~policyllm.testing.fuzz_profile`
on a profile (a :class:`~policyllm.spec.Profile` or a YAML path) and fails the test with the
counterexample as YAML when a guard property breaks; it returns the report otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from ..spec import Profile, load_profile
from .fuzz import FuzzReport, fuzz_profile

__all__ = ["policyllm_fuzz"]


@pytest.fixture
def policyllm_fuzz() -> Callable[..., FuzzReport]:
    """Fuzz a profile's guard; fails the test with the counterexample as YAML."""

    def run(profile: Profile | str | Path, n: int = 200, **options: Any) -> FuzzReport:
        loaded = profile if isinstance(profile, Profile) else load_profile(profile)
        report = fuzz_profile(loaded, n, **options)
        if not report.passed:
            pytest.fail("guard property broken; counterexample:\n" + report.to_yaml(),
                        pytrace=False)
        return report

    return run
