"""The bag round trip: a simulated drive -> a rosbag (written with rosbags) -> LLMxRobot windows
(``dataset from-bag``) -> ``eval decision``; and the Frenet conversion both ways."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from policyllm.bridge import BagError, FrenetConverter, read_odometry_bag, write_odometry_bag
from policyllm.bridge.bag import windows_from_samples
from policyllm.cli import app
from policyllm.eval.checks import PAPER_CHECKS
from policyllm.sim.loop import simulate
from policyllm.sim.registry import get_track
from policyllm.sim.vehicle import CarState
from policyllm.spec import default_profile
from policyllm.stages.choice import answer_words
from policyllm.stages.windows import window_from_states

pytest.importorskip("rosbags", reason="rosbags is in the [ros] extra")

PROFILE = default_profile()
TRACK = get_track("oval")
EPOCH = 1.7e9  # [s] stamps as a robot's clock gives them
# a perfect instruction compiler's answers (scripted: the round trip, not the model, is tested
# here; with --no-rag each paper instruction goes to it once, in the order of PAPER_CHECKS)
RIGHT = ["stop", "reverse", "forward", "oscillate", "left wall", "centerline", "faster than",
         "racing line"]
ORACLE = [{"words": answer_words(c.instruction), "behaviour": b,
           **({"speed": 3} if b == "faster than" else {})}
          for c, b in zip(PAPER_CHECKS, RIGHT, strict=True)]


def _states(traj, every: int = 5, offset_s: float = 0.0) -> list[CarState]:
    names = list(traj.states)
    return [replace(CarState(**{n: traj.states[n][i].item() for n in names}),
                    time=float(traj.states["time"][i]) + offset_s)
            for i in range(0, len(traj.states["time"]), every)]


@pytest.fixture(scope="module")
def drive() -> list[CarState]:
    """8 s forward with the default set, then 6 s with a committed reverse set."""
    forward = simulate(PROFILE, TRACK, seconds=8.0)
    reverse = simulate(PROFILE, TRACK, seconds=6.0,
                       params={"v_min": -3.0, "v_max": -1.0, "qv": 10.0})
    return _states(forward) + _states(reverse, offset_s=8.05)


def _samples(states, frame="raceline"):
    converter = FrenetConverter(TRACK, frame)
    return [replace(converter.to_sample(s), time_s=EPOCH + s.time) for s in states]


@pytest.mark.parametrize("frame", ["raceline", "centerline"])
def test_odometry_to_car_state_inverts_the_simulator(drive, frame) -> None:
    back = FrenetConverter(TRACK, frame)
    for state, sample in zip(drive, _samples(drive, frame), strict=True):
        got = back.to_car_state(sample)
        for name in ("s_pos", "d_pos", "s_speed", "d_speed", "d_left", "d_right", "d_race", "v"):
            assert getattr(got, name) == pytest.approx(getattr(state, name), abs=1e-6), name
        assert (got.reversing, got.crashed) == (state.reversing, state.crashed)
    with pytest.raises(ValueError, match="non-finite"):
        back.to_car_state(replace(sample, s_m=float("nan")))


@pytest.mark.parametrize("version", ["ros1", "ros2"])
def test_drive_to_bag_to_windows_to_eval_decision(tmp_path, drive, version) -> None:
    bag = tmp_path / ("drive.bag" if version == "ros1" else "drive_ros2")
    samples = _samples(drive)
    assert write_odometry_bag(bag, samples, version=version) == len(samples)
    read = read_odometry_bag(bag)
    assert len(read) == len(samples)
    assert read[10].s_m == pytest.approx(samples[10].s_m)
    assert read[10].time_s == pytest.approx(samples[10].time_s, abs=1e-6)

    # windows from the bag are the windows drive builds from the simulator's own states
    windows, skipped = windows_from_samples(read, TRACK, window_s=2.0, samples_per=10)
    assert skipped == 0 and len(windows) == 7
    end = drive[0].time + 2.0
    direct = window_from_states([s for s in drive if end - 2.0 - 1e-9 <= s.time <= end + 1e-9],
                                10, TRACK)
    for channel in ("s_pos", "d_pos", "s_speed", "d_left", "d_right", "d_race"):
        assert np.allclose(getattr(windows[0], channel), getattr(direct, channel), atol=1e-6)
    assert not windows[0].reversing and windows[-1].reversing

    out, report = tmp_path / "dataset", tmp_path / "report.json"
    replies = tmp_path / "replies.json"
    replies.write_text(json.dumps(ORACLE))
    runner = CliRunner()
    result = runner.invoke(app, ["dataset", "from-bag", str(bag), "--out", str(out), "--track",
                                 "oval", "--json", str(tmp_path / "ds.json")])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "ds.json").read_text())
    assert manifest["windows"] == 7 and manifest["messages"] == len(samples)
    assert 0 < manifest["positive_rate"]["Reverse the car"] < 1
    result = runner.invoke(app, ["eval", "decision", "--dataset", str(out), "--mode",
                                 "compiled", "--no-rag", "--checks", "paper", "--backend", "scripted",
                                 "--model", str(replies), "--json", str(report)])
    assert result.exit_code == 0, result.output
    data = json.loads(report.read_text())
    assert data["n"] == 7 and set(data["cases"]) >= {"Reverse the car", "Drive forward"}
    # the checks label the bag's windows the way the behaviours judge them: all correct
    assert data["overall"] == 1.0
    # the paper's eight instructions compile from their slots alone: the model is not asked
    assert data["model_calls"] == 0


def test_from_bag_reads_the_walls_from_a_forzaeth_map(tmp_path, drive) -> None:
    from policyllm.sim.track_io import save_forzaeth_json

    waypoints = tmp_path / "global_waypoints.json"
    save_forzaeth_json(TRACK, waypoints)
    bag = tmp_path / "drive.bag"
    write_odometry_bag(bag, _samples(drive[:120]))
    out = tmp_path / "ds"
    result = CliRunner().invoke(app, ["dataset", "from-bag", str(bag), "--out", str(out),
                                      "--map", str(waypoints), "--json", str(tmp_path / "m.json")])
    assert result.exit_code == 0, result.output
    windows = json.loads((out / "bag.json").read_text())
    direct = [s for s in drive if s.time <= drive[0].time + 2.0 + 1e-9]
    # the map's walls, to within the resampling of the saved waypoints
    assert windows[0]["d_left"][0] == pytest.approx(direct[0].d_left, abs=0.02)
    assert windows[0]["d_right"][-1] == pytest.approx(direct[-1].d_right, abs=0.02)


def test_bad_bags_give_clear_errors(tmp_path, drive) -> None:
    with pytest.raises(BagError, match="no such bag"):
        read_odometry_bag(tmp_path / "missing.bag")
    bag = tmp_path / "other.bag"
    write_odometry_bag(bag, _samples(drive[:5]), topic="/odom")
    with pytest.raises(BagError, match=r"no topic '/car_state/odom_frenet'.*?/odom"):
        read_odometry_bag(bag)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(BagError, match="cannot read the bag"):
        read_odometry_bag(junk)
    result = CliRunner().invoke(app, ["dataset", "from-bag", str(bag), "--out",
                                      str(tmp_path / "o"), "--track", "oval"])
    assert result.exit_code != 0 and "no topic" in result.output
