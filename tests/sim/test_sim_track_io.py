"""TUMFTM CSV and ForzaETH JSON loaders: the shipped test files and every error path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from policyllm.sim import TrackError, get_track, load_forzaeth_json, load_tumftm_csv
from policyllm.sim.track_io import CSV_HEADER, save_forzaeth_json, save_tumftm_csv

DATA = Path(__file__).resolve().parents[1] / "data" / "tracks"
CSV = DATA / "kidney_centerline.csv"
JSON = DATA / "triangle_global_waypoints.json"


def test_csv_test_track_loads() -> None:
    track = load_tumftm_csv(CSV)
    assert track.name == "kidney_centerline"
    assert 40.0 < track.length < 60.0
    width = track.centerline.d_left + track.centerline.d_right
    assert width.min() == pytest.approx(1.7, abs=0.02)
    assert width.max() == pytest.approx(2.3, abs=0.02)


def test_json_test_track_keeps_its_racing_line_and_speeds() -> None:
    track = load_forzaeth_json(JSON)
    data = json.loads(JSON.read_text())["global_traj_wpnts_iqp"]["wpnts"]
    xs = np.array([w["x_m"] for w in data])
    ys = np.array([w["y_m"] for w in data])
    speeds = np.array([w["vx_mps"] for w in data])
    s, d = track.raceline.to_frenet_many(xs, ys)
    assert np.abs(d).max() < 1e-3  # the file's points lie on the racing line
    assert np.allclose(track.speed_at(s), speeds, atol=0.05)
    width = track.centerline.d_left + track.centerline.d_right
    assert np.allclose(width, 2.0, atol=0.02)


def test_registry_loads_files_by_path() -> None:
    assert get_track(str(CSV)).name == "kidney_centerline"
    assert get_track(JSON).name == "triangle_global_waypoints"


def test_save_and_reload_round_trip(tmp_path: Path) -> None:
    track = get_track("oval")
    save_tumftm_csv(track, tmp_path / "oval.csv")
    save_forzaeth_json(track, tmp_path / "oval.json")
    from_csv = load_tumftm_csv(tmp_path / "oval.csv")
    from_json = load_forzaeth_json(tmp_path / "oval.json")
    assert from_csv.length == pytest.approx(track.length, rel=2e-3)
    assert from_json.raceline.length == pytest.approx(track.raceline.length, rel=2e-3)
    assert from_json.length == pytest.approx(track.length, rel=5e-3)


# ---------------------------------------------------------------- malformed CSV
def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _csv_rows(count: int = 40) -> list[str]:
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return [f"{8 * np.cos(a):.4f},{5 * np.sin(a):.4f},1.0,1.0" for a in t]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("1.0,2.0,3.0\n", "line 2: expected 4 comma-separated numbers"),
        ("1.0,abc,1.0,1.0\n", "line 2: 'abc' is not a number"),
        ("1.0,2.0,-1.0,1.0\n", "line 2: track widths must be positive"),
        ("1.0,nan,1.0,1.0\n", "line 2: 'nan' is not a finite number"),
    ],
)
def test_csv_bad_row_names_file_and_line(tmp_path: Path, body: str, message: str) -> None:
    path = _write(tmp_path, "bad.csv", "# x_m, y_m, w_tr_right_m, w_tr_left_m\n" + body)
    with pytest.raises(TrackError) as info:
        load_tumftm_csv(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_csv_too_few_points(tmp_path: Path) -> None:
    path = _write(tmp_path, "short.csv", "\n".join(_csv_rows(5)) + "\n")
    with pytest.raises(TrackError, match="at least 10 points"):
        load_tumftm_csv(path)


def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TrackError, match="file not found"):
        load_tumftm_csv(tmp_path / "nope.csv")


def test_csv_walls_beyond_a_tight_turn_are_clipped(tmp_path: Path) -> None:
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    rows = [f"{1.5 * np.cos(a):.4f},{1.5 * np.sin(a):.4f},1.0,2.0" for a in t]
    path = _write(tmp_path, "tight.csv", "\n".join(rows) + "\n")
    track = load_tumftm_csv(path)  # the left (inner) wall, 2 m, lies beyond the 1.5 m radius
    line = track.centerline
    assert track.wall_clip.points == len(line.s)
    assert np.all(line.d_left * line.kappa <= track.wall_clip.fraction + 1e-9)
    assert track.wall_clip.largest_m == pytest.approx(2.0 - 0.9 * 1.5, abs=0.02)
    original_left, original_right = track.walls_original
    assert np.allclose(original_left, 2.0, atol=0.02) and np.allclose(line.d_right, 1.0, atol=0.02)
    assert track.summary()["points_clipped"] == track.wall_clip.points


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ("# x_m, y_m, w_left, w_right", "line 1: the header names x_m, y_m, w_left, w_right"),
        ("x, y, a, b", "line 1: the header names x, y, a, b"),
    ],
)
def test_csv_wrong_header_is_refused(tmp_path: Path, header: str, message: str) -> None:
    path = _write(tmp_path, "hdr.csv", header + "\n" + "\n".join(_csv_rows()) + "\n")
    with pytest.raises(TrackError, match=message) as info:
        load_tumftm_csv(path)
    assert str(path) in str(info.value)


def test_csv_header_in_another_order_is_read_by_name(tmp_path: Path) -> None:
    rows = [",".join([*r.split(",")[:2], "0.8", "1.2"]) for r in _csv_rows()]
    path = _write(tmp_path, "hdr.csv", "x_m,y_m,w_tr_left_m,w_tr_right_m\n" + "\n".join(rows))
    line = load_tumftm_csv(path).centerline
    assert np.allclose(line.d_left, 0.8, atol=0.02) and np.allclose(line.d_right, 1.2, atol=0.02)


def test_csv_self_intersecting_centerline_names_the_rows(tmp_path: Path) -> None:
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)  # a figure eight crosses itself
    rows = [f"{8 * np.sin(a):.4f},{4 * np.sin(2 * a):.4f},0.5,0.5" for a in t]
    path = _write(tmp_path, "eight.csv", CSV_HEADER + "\n" + "\n".join(rows) + "\n")
    with pytest.raises(TrackError, match=r"crosses itself: the segment from line \d+ crosses "
                                         r"the one from line \d+") as info:
        load_tumftm_csv(path)
    assert str(path) in str(info.value)


def test_csv_fit_residual_is_reported(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    xy = np.column_stack([6 * np.cos(t), 6 * np.sin(t)]) + rng.uniform(-0.01, 0.01, (300, 2))
    rows = [f"{x:.5f},{y:.5f},1.0,1.0" for x, y in xy]
    track = load_tumftm_csv(_write(tmp_path, "noisy.csv", "\n".join(rows) + "\n"))
    assert track.fit["method"] == "smoothing spline"
    assert 0.002 < track.fit["residual_rms_m"] < 0.02
    assert track.summary()["fit_residual_rms_m"] == track.fit["residual_rms_m"]


def test_csv_closing_duplicate_is_accepted(tmp_path: Path) -> None:
    rows = _csv_rows()
    path = _write(tmp_path, "closed.csv", "\n".join([*rows, rows[0]]) + "\n")
    assert load_tumftm_csv(path).length > 30.0


# ---------------------------------------------------------------- malformed JSON
def _wpnts(count: int = 40) -> list[dict[str, float]]:
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return [
        {"s_m": float(i), "x_m": float(8 * np.cos(a)), "y_m": float(5 * np.sin(a)),
         "d_left": 1.0, "d_right": 1.0, "psi_rad": 0.0, "kappa_radpm": 0.0, "vx_mps": 3.0}
        for i, a in enumerate(t)
    ]


def _json_file(tmp_path: Path, data: object) -> Path:
    return _write(tmp_path, "wp.json", json.dumps(data))


def test_json_minimal_valid_file(tmp_path: Path) -> None:
    path = _json_file(tmp_path, {"global_traj_wpnts_iqp": {"wpnts": _wpnts()}})
    track = load_forzaeth_json(path)
    assert np.allclose(track.v_ref, 3.0)


def test_json_not_json(tmp_path: Path) -> None:
    path = _write(tmp_path, "wp.json", "{not json")
    with pytest.raises(TrackError, match="not valid JSON") as info:
        load_forzaeth_json(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2, 3], "top level must be a JSON object"),
        ({"other": {}}, "missing 'global_traj_wpnts_iqp'"),
        ({"global_traj_wpnts_iqp": {"points": []}}, "must hold a 'wpnts' list"),
        ({"global_traj_wpnts_iqp": {"wpnts": _wpnts(4)}}, "at least 10 waypoints"),
    ],
)
def test_json_structure_errors(tmp_path: Path, data: object, message: str) -> None:
    with pytest.raises(TrackError, match=message):
        load_forzaeth_json(_json_file(tmp_path, data))


def test_json_waypoint_field_errors(tmp_path: Path) -> None:
    points = _wpnts()
    del points[3]["d_left"]
    with pytest.raises(TrackError, match=r"wpnts\[3\] lacks 'd_left'"):
        load_forzaeth_json(_json_file(tmp_path, {"global_traj_wpnts_iqp": {"wpnts": points}}))
    points = _wpnts()
    points[5]["vx_mps"] = "fast"
    with pytest.raises(TrackError, match=r"wpnts\[5\]\.vx_mps is not a number"):
        load_forzaeth_json(_json_file(tmp_path, {"global_traj_wpnts_iqp": {"wpnts": points}}))
    points = _wpnts()
    points[7]["d_right"] = -0.2
    with pytest.raises(TrackError, match="d_left and d_right must be positive"):
        load_forzaeth_json(_json_file(tmp_path, {"global_traj_wpnts_iqp": {"wpnts": points}}))
    points = _wpnts()
    points[2]["vx_mps"] = 0.0
    with pytest.raises(TrackError, match="vx_mps must be positive"):
        load_forzaeth_json(_json_file(tmp_path, {"global_traj_wpnts_iqp": {"wpnts": points}}))


def test_unknown_extension(tmp_path: Path) -> None:
    path = _write(tmp_path, "track.txt", "hello")
    with pytest.raises(TrackError, match="no such built-in track"):
        get_track(str(tmp_path / "missing.txt"))
    with pytest.raises(TrackError, match="unknown track file type"):
        get_track(str(path))


def test_track_error_is_a_value_error() -> None:
    err = TrackError("f.csv", "broken")
    assert isinstance(err, ValueError)
    assert str(err) == "f.csv: broken"


def test_csv_absurd_coordinates(tmp_path: Path) -> None:
    rows = _csv_rows()
    rows[4] = "1e300,0.0,1.0,1.0"
    path = _write(tmp_path, "huge.csv", "\n".join(rows) + "\n")
    with pytest.raises(TrackError, match="coordinates beyond"):
        load_tumftm_csv(path)
