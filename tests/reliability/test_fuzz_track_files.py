"""Fuzzing the track readers (TUMFTM CSV, ForzaETH JSON): every malformed file raises
TrackError naming the file, never a numpy/scipy/json traceback; a file that loads is a track."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rel_strategies import EXTREME_FLOATS, FUZZ, mutated, random_values

from policyllm.sim.track import Track, TrackError
from policyllm.sim.track_io import load_track_file


def _ring(n: int = 40, radius: float = 6.0) -> np.ndarray:
    theta = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(theta), 0.7 * radius * np.sin(theta)])


def _csv_rows(n: int = 40) -> list[list[float]]:
    return [[round(float(x), 4), round(float(y), 4), 1.0, 1.0] for x, y in _ring(n)]


def _csv_text(rows: list[list[Any]]) -> str:
    lines = ["# x_m, y_m, w_tr_right_m, w_tr_left_m"]
    lines += [",".join(str(v) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def _forza_data(n: int = 40) -> dict[str, Any]:
    points = []
    xy = _ring(n)
    for i, (x, y) in enumerate(xy):
        points.append({"id": i, "s_m": float(i), "x_m": float(x), "y_m": float(y),
                       "d_left": 1.0, "d_right": 1.0, "psi_rad": 0.0, "kappa_radpm": 0.0,
                       "vx_mps": 2.0})
    return {"global_traj_wpnts_iqp": {"wpnts": points}}


def _check(text: str | bytes, suffix: str) -> Track | None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"track{suffix}"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        try:
            track = load_track_file(path)
        except TrackError as exc:
            assert str(path) in str(exc), f"the error does not name the file: {exc}"
            assert exc.problem.strip()
            return None
    assert isinstance(track, Track)
    assert track.length > 0 and math.isfinite(track.length)
    assert np.all(np.isfinite(track.v_ref)) and np.all(track.v_ref > 0)
    return track


def test_the_base_files_load() -> None:
    assert _check(_csv_text(_csv_rows()), ".csv") is not None
    assert _check(json.dumps(_forza_data()), ".json") is not None


@FUZZ
@given(st.one_of(st.text(max_size=300), st.binary(max_size=300)),
       st.sampled_from([".csv", ".json"]))
def test_random_text_gives_track_errors(text: str | bytes, suffix: str) -> None:
    _check(text, suffix)


@FUZZ
@given(random_values())
def test_random_json_gives_track_errors(data: Any) -> None:
    try:
        text = json.dumps(data, allow_nan=True)
    except (TypeError, ValueError):
        text = str(data)
    _check(text, ".json")


@FUZZ
@given(mutated(_forza_data(12), max_mutations=2))
def test_mutated_forzaeth_files_give_track_errors(data: Any) -> None:
    _check(json.dumps(data, allow_nan=True), ".json")


@FUZZ
@given(st.lists(st.lists(st.one_of(EXTREME_FLOATS, st.integers(-5, 5), st.text(max_size=4)),
                         min_size=0, max_size=6), min_size=0, max_size=30))
def test_random_csv_rows_give_track_errors(rows: list[list[Any]]) -> None:
    _check(_csv_text(rows), ".csv")


@FUZZ
@given(st.integers(0, 39), st.integers(0, 3), st.one_of(EXTREME_FLOATS, st.just("x")))
def test_one_bad_csv_value(row: int, column: int, value: Any) -> None:
    rows = _csv_rows()
    rows[row][column] = value
    _check(_csv_text(rows), ".csv")


@FUZZ
@given(st.floats(1e-6, 1e6), st.floats(1e-6, 1e6), st.integers(10, 60))
def test_scaled_rings_with_any_width(radius: float, width: float, n: int) -> None:
    rows = [[float(x), float(y), width, width] for x, y in _ring(n, radius)]
    _check(_csv_text(rows), ".csv")


@pytest.mark.parametrize(
    ("text", "suffix"),
    [
        (_csv_text([[0, 0, 1, 1]] * 20), ".csv"),  # every point the same
        (_csv_text([[i, 0, 1, 1] for i in range(20)]), ".csv"),  # a straight line, not a loop
        (_csv_text([[i % 2, i // 2, 1, 1] for i in range(20)]), ".csv"),  # zig-zag
        (_csv_text([[1e300 * math.cos(t), 1e300 * math.sin(t), 1, 1]
                    for t in np.linspace(0, 6, 20)]), ".csv"),
        (_csv_text([[1e-9 * math.cos(t), 1e-9 * math.sin(t), 1, 1]
                    for t in np.linspace(0, 6, 20)]), ".csv"),
        (_csv_text([[*r[:2], 50.0, 50.0] for r in _csv_rows()]), ".csv"),  # walls fold over
        ("[" * 100_000 + "]" * 100_000, ".json"),
        (json.dumps({"global_traj_wpnts_iqp": {"wpnts": [{"x_m": 1}] * 12}}), ".json"),
        (json.dumps({"global_traj_wpnts_iqp": {"wpnts": [
            {**p, "x_m": 10**400} for p in _forza_data()["global_traj_wpnts_iqp"]["wpnts"]]}}),
         ".json"),
        (json.dumps({"global_traj_wpnts_iqp": {"wpnts": [
            {**p, "vx_mps": 0.0} for p in _forza_data()["global_traj_wpnts_iqp"]["wpnts"]]}}),
         ".json"),
        (json.dumps({"global_traj_wpnts_iqp": {"wpnts": [
            {**p, "d_left": 1e-9} for p in _forza_data()["global_traj_wpnts_iqp"]["wpnts"]]}}),
         ".json"),
        ("\ufeff" + _csv_text(_csv_rows()), ".csv"),
    ],
)
def test_edge_track_files(text: str, suffix: str) -> None:
    _check(text, suffix)


def test_unknown_extension_and_directory() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        with pytest.raises(TrackError, match="unknown track file type"):
            load_track_file(Path(tmp) / "t.txt")
        folder = Path(tmp) / "dir.csv"
        folder.mkdir()
        with pytest.raises(TrackError, match=str(folder)):
            load_track_file(folder)
