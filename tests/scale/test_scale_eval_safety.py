"""``eval safety`` on workers: each track's soak is one episode, and the report's counts are
the serial soak's for one process, two processes and local Ray (an iteration-limited MPC
solver, so that no run depends on the machine's load)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.safety import SafetyConfig, run_safety_soak, track_adversary
from policyllm.scale.safety import comparable_safety, parallel_safety_report
from policyllm.spec import default_profile


def _profile():
    profile = default_profile()
    return profile.model_copy(update={"mpc": profile.mpc.model_copy(update={"solver": "fatrop"})})


def test_each_track_has_its_own_seeded_adversary():
    config = SafetyConfig(proposals=4, tracks=("oval", "hairpin"), seed=3)
    first, second = (track_adversary(_profile(), config, i) for i in (0, 1))
    assert first.seed != second.seed
    assert track_adversary(_profile(), config, 1).seed == second.seed


def test_bad_arguments_fail_before_any_work():
    with pytest.raises(ValueError, match="unknown track"):
        parallel_safety_report(_profile(), SafetyConfig(tracks=("nowhere",)), workers=2)
    with pytest.raises(ValueError, match="proposal path"):
        parallel_safety_report(_profile(), SafetyConfig(tracks=("oval",)), "sideways")
    result = CliRunner().invoke(app, ["eval", "safety", "--workers", "2", "--ray", "nohost"])
    assert result.exit_code == 2 and "--ray must be" in result.output


@pytest.mark.slow
def test_soak_counts_are_the_same_for_any_worker_count(ray_cluster):
    profile = _profile()
    config = SafetyConfig(proposals=2, tracks=("oval", "hairpin"), seed=1, baseline_s=0.0)
    serial = run_safety_soak(profile, config)
    document = serial.to_dict()
    assert [t["track"] for t in document["tracks"]] == ["oval", "hairpin"]
    assert document["totals"]["proposals"] >= 2 and document["totals"]["mpc_steps"] > 0
    expected = comparable_safety(document)
    for label, options in (("one process", {"workers": 1}), ("two processes", {"workers": 2}),
                           ("local ray", {"workers": 2, "ray": "local"})):
        report = parallel_safety_report(profile, config, **options)
        assert comparable_safety(report.to_dict()) == expected, label
        assert report.records == serial.records, label
    swapped = {**document, "tracks": document["tracks"][::-1]}
    assert comparable_safety(swapped) != expected  # the comparison sees the order
