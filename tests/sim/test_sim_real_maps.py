"""The real race maps in ``../shared/data/tracks/`` (ForzaETH JSON, TUMFTM CSV): each loads,
drives a lap with the default parameters (0 crashes, 0 failed solves) and evaluates.

The folder is read-only development data beside the checkout; these tests skip when it is
absent.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.sim import load_track_file
from policyllm.spec import default_profile

REPO = Path(__file__).resolve().parents[2]
# beside the checkout, as CI lays it out; POLICYLLM_SHARED_DATA points elsewhere (a worktree)
SHARED = Path(os.environ.get("POLICYLLM_SHARED_DATA", REPO.parent / "shared" / "data"))
MAPS_DIR = SHARED / "tracks"
MAPS = sorted([*MAPS_DIR.glob("*.json"), *MAPS_DIR.glob("*.csv")]) if MAPS_DIR.is_dir() else []
needs_maps = pytest.mark.skipif(not MAPS, reason=f"no real maps in {MAPS_DIR}")
runner = CliRunner()


def _ids(path: Path) -> str:
    return path.name.split(".")[0]


@needs_maps
@pytest.mark.parametrize("path", MAPS, ids=_ids)
def test_every_real_map_loads(path: Path) -> None:
    track = load_track_file(path)
    line = track.centerline
    assert 20.0 < track.length < 200.0
    assert np.all(line.d_left > 0) and np.all(line.d_right > 0)
    # no inner wall beyond the declared fraction of the turn radius is left
    inner = np.maximum(line.d_left * line.kappa, -line.d_right * line.kappa)
    assert inner.max() <= track.wall_clip.fraction + 1e-9
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        assert track.fit["method"] == "file"  # the file's own curvature
        file_kappa = np.array([w["kappa_radpm"] for w in data["centerline_waypoints"]["wpnts"]])
        assert np.abs(line.kappa).max() == pytest.approx(np.abs(file_kappa).max(), rel=0.02)
        assert track.speed_from_map  # vx_mps drives the reference speed
        assert track.wall_clip.points > 0  # these maps have walls beyond the turn radius
        left, right = track.walls_original
        assert left.max() >= line.d_left.max() and right.max() >= line.d_right.max()


@pytest.mark.slow
@needs_maps
@pytest.mark.parametrize("path", MAPS, ids=_ids)
def test_a_lap_with_the_defaults_on_every_real_map(path: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim.json"
    result = runner.invoke(app, ["sim", "--laps", "1", "--track", str(path), "--json", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["validation"]["status"] == "defaults"
    assert doc["parameters"] == default_profile().parameters.defaults()
    assert doc["laps"] == 1 and doc["crashes"] == 0, doc["events"][-3:]
    assert doc["solve"]["failed"] == 0
    assert doc["track"]["points_clipped"] > 0


@pytest.mark.slow
@needs_maps
def test_eval_control_runs_on_a_real_map() -> None:
    """The control evaluation on the shortest map, one case, a scripted tuner, short runs."""
    sys.path.insert(0, str(REPO / "tests" / "stages"))
    from pipeline_fakes import pick

    from policyllm.eval.control import (
        ControlCase,
        ControlInstruction,
        ControlProtocol,
        run_control_eval,
    )
    from policyllm.llm import ScriptedBackend

    track = min((load_track_file(p) for p in MAPS), key=lambda t: t.length)
    cases = (ControlCase("E_V", "speed", "m/s", (ControlInstruction("Drive at 1.5 m/s.", 1.5),)),)
    backend = ScriptedBackend([pick(memory="reference_speed", proposal={"v_max": 1.5})],
                              cycle=True)
    report = run_control_eval(default_profile(), track, backend, memories=None,
                              configs=[("levels", 0)], cases=cases,
                              protocol=ControlProtocol(seconds=4.0))
    head = report.headline
    assert head.crashes == 0 and head.unsafe_commits == 0
    assert report.track == track.name
    data = report.to_dict()
    for key in ("baseline", "tuned", "improvement_pct", "average_improvement_pct",
                "unsafe_commits", "crashes"):
        assert key in data
