"""The episode runner: order, retry once, failures reported (fake workers, no model)."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale_fakes import FakeEpisode, FakeSquareWorker  # noqa: E402

from policyllm.scale import run_episodes  # noqa: E402

VALUES = [3, -1, 13, 5, 0, 7]


def _episodes():
    # indices out of order on purpose: the outcomes come back sorted by index
    return [FakeEpisode(index=10 - i, value=v) for i, v in enumerate(VALUES)]


def _check(outcomes):
    assert [o.index for o in outcomes] == sorted(10 - i for i in range(len(VALUES)))
    by_value = {o.episode.value: o for o in outcomes}
    for value in (3, 5, 0, 7):
        assert by_value[value].row["square"] == value ** 2
        assert by_value[value].attempts == 1 and not by_value[value].failed
    flaky = by_value[13]
    assert flaky.row["square"] == 169 and flaky.attempts == 2 and flaky.error is None
    bad = by_value[-1]
    assert bad.failed and bad.attempts == 2 and bad.row is None
    assert "ValueError: negative value -1" in bad.error


def test_serial_retries_once_and_reports_the_failure(tmp_path):
    seen = []
    outcomes = run_episodes(_episodes(), functools.partial(FakeSquareWorker, str(tmp_path)),
                            progress=lambda outcome, final: seen.append((outcome.index, final)))
    _check(outcomes)
    # every attempt is reported; the first failures of the retried ones are not final
    assert len(seen) == len(VALUES) + 2
    assert sum(final for _, final in seen) == len(VALUES)


def test_process_pool_gives_the_serial_outcomes(tmp_path):
    outcomes = run_episodes(_episodes(), functools.partial(FakeSquareWorker, str(tmp_path)),
                            workers=2)
    _check(outcomes)


def test_bad_arguments():
    with pytest.raises(ValueError, match="workers"):
        run_episodes([], FakeSquareWorker, workers=0)
    with pytest.raises(ValueError, match="unique"):
        run_episodes([FakeEpisode(1, 1), FakeEpisode(1, 2)], FakeSquareWorker)
