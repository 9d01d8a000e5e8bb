"""``bench guard`` times the closed-loop rollout check on track states."""

from __future__ import annotations

from policyllm import default_profile
from policyllm.eval.bench_guard import bench_guard


def test_the_bench_reports_reviews_with_rollouts_on_a_track():
    profile = default_profile()
    result = bench_guard(profile.parameters, n=4, rollout_n=3, mpc=profile.mpc)
    section = result["with_rollout"]
    assert section["track"] == "twisty" and section["n"] == 3
    assert section["invalid_commits"] == 0
    # every review got a context with the horizon check; the rollout ran unless nothing changed
    assert section["horizon_check"]["n"] >= 1
    assert section["rollout"].get("n", 0) + section["by_status"].get("rejected", 0) >= 1


def test_no_context_no_rollout_section():
    profile = default_profile()
    result = bench_guard(profile.parameters, n=3, with_context=False, mpc=profile.mpc)
    assert "with_rollout" not in result
