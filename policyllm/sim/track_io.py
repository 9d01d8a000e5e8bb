"""Read (and write) track files: F1TENTH / TUMFTM centerline CSV and ForzaETH waypoint JSON.

- TUMFTM CSV: ``# x_m, y_m, w_tr_right_m, w_tr_left_m`` — one centerline point per row with
  the distances to the right and left wall; fitted with a smoothing spline. Lines starting
  with ``#`` after the header are comments.
- ForzaETH ``global_waypoints.json``: ``centerline_waypoints.wpnts[]`` (the centerline, its
  ``kappa_radpm`` and wall distances) and ``global_traj_wpnts_iqp.wpnts[]`` with ``s_m, x_m,
  y_m, d_left, d_right, psi_rad, kappa_radpm, vx_mps`` (the optimised racing line and its
  speed profile). A curvature that does not match the points' headings is replaced by the
  points' own (logged).

A closed loop may repeat its first point at the end; the duplicate is dropped. Every problem
raises :class:`TrackError` naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .track import Track, TrackError, build_track
from .track_checks import MIN_POINTS

__all__ = [
    "load_tumftm_csv",
    "load_forzaeth_json",
    "load_track_file",
    "save_tumftm_csv",
    "save_forzaeth_json",
    "FORZAETH_FIELDS",
]

CSV_HEADER = "# x_m, y_m, w_tr_right_m, w_tr_left_m"
CSV_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
FORZAETH_FIELDS = ("s_m", "x_m", "y_m", "d_left", "d_right", "psi_rad", "kappa_radpm", "vx_mps")
CENTERLINE_FIELDS = FORZAETH_FIELDS[:-1]
_MIN_POINTS = MIN_POINTS


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrackError(str(path), "file not found") from None
    except IsADirectoryError:
        raise TrackError(str(path), "is a directory, not a track file") from None
    except UnicodeDecodeError:
        raise TrackError(str(path), "is not a UTF-8 text file") from None


def _drop_closing_duplicate(*columns: np.ndarray) -> tuple[np.ndarray, ...]:
    x, y = columns[0], columns[1]
    if len(x) > 1 and math.hypot(x[-1] - x[0], y[-1] - y[0]) < 1e-6:
        return tuple(c[:-1] for c in columns)
    return columns


def _header_order(source: str, number: int, text: str) -> list[int] | None:
    """Column order from a header line (None when the line is not a header)."""
    names = [n.strip().lower() for n in text.lstrip("#").split(",")]
    if not any(ch.isalpha() for ch in text):
        return None
    if sorted(names) != sorted(CSV_COLUMNS):
        raise TrackError(source, f"line {number}: the header names {', '.join(names)}; "
                                 f"expected {', '.join(CSV_COLUMNS)}")
    return [names.index(c) for c in CSV_COLUMNS]


def load_tumftm_csv(path: str | Path, name: str | None = None) -> Track:
    """Load a TUMFTM / F1TENTH centerline CSV (``x_m, y_m, w_tr_right_m, w_tr_left_m``).

    The first line may be a header (``#`` optional) naming the four columns in any order; a
    header naming other columns is refused. The centerline is a smoothing spline through the
    points (its residual is in ``Track.fit``).
    """
    path = Path(path)
    source = str(path)
    rows: list[tuple[float, float, float, float]] = []
    numbers: list[int] = []
    order = [0, 1, 2, 3]
    header_seen = False
    for number, raw in enumerate(_read_text(path).lstrip("\ufeff").splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if not header_seen and not rows:
            header_seen = True
            found = _header_order(source, number, line)
            if found is not None:
                order = found
                continue
        if line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if len(fields) != 4:
            raise TrackError(
                source,
                f"line {number}: expected 4 comma-separated numbers "
                f"({', '.join(CSV_COLUMNS)}), got {len(fields)}",
            )
        values = []
        for field in (fields[i] for i in order):
            try:
                value = float(field)
            except ValueError:
                raise TrackError(source, f"line {number}: {field!r} is not a number") from None
            if not math.isfinite(value):
                raise TrackError(source, f"line {number}: {field!r} is not a finite number")
            values.append(value)
        if values[2] <= 0 or values[3] <= 0:
            raise TrackError(source, f"line {number}: track widths must be positive")
        rows.append((values[0], values[1], values[2], values[3]))
        numbers.append(number)
    if len(rows) < _MIN_POINTS:
        raise TrackError(source, f"needs at least {_MIN_POINTS} points, found {len(rows)}")
    data = np.array(rows)
    x, y, w_right, w_left = _drop_closing_duplicate(*data.T)
    return build_track(name or path.stem, x, y, w_right, w_left, source=source, smooth=True,
                       row=lambda i: f"line {numbers[i]}")


def _waypoints(source: str, data: Any) -> list[dict[str, Any]]:
    if not isinstance(data, dict):
        raise TrackError(source, "top level must be a JSON object")
    block = data.get("global_traj_wpnts_iqp")
    if block is None:
        raise TrackError(source, "missing 'global_traj_wpnts_iqp'")
    if not isinstance(block, dict) or not isinstance(block.get("wpnts"), list):
        raise TrackError(source, "'global_traj_wpnts_iqp' must hold a 'wpnts' list")
    return block["wpnts"]


def _columns(source: str, points: list[Any], where: str,
             fields: tuple[str, ...] = FORZAETH_FIELDS) -> dict[str, np.ndarray]:
    if len(points) < _MIN_POINTS:
        raise TrackError(source, f"{where} needs at least {_MIN_POINTS} waypoints, "
                                 f"found {len(points)}")
    columns: dict[str, list[float]] = {f: [] for f in fields}
    for i, point in enumerate(points):
        if not isinstance(point, dict):
            raise TrackError(source, f"{where}[{i}] is not an object")
        for field in fields:
            if field not in point:
                raise TrackError(source, f"{where}[{i}] lacks {field!r}")
            value = point[field]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TrackError(source, f"{where}[{i}].{field} is not a number ({value!r})")
            try:
                number = float(value)
            except OverflowError:  # a JSON integer beyond the float range
                raise TrackError(source, f"{where}[{i}].{field} is too large") from None
            if not math.isfinite(number):
                raise TrackError(source, f"{where}[{i}].{field} is not finite")
            columns[field].append(number)
    out = {k: np.array(v) for k, v in columns.items()}
    bad = np.flatnonzero((out["d_left"] <= 0) | (out["d_right"] <= 0))
    if len(bad):
        raise TrackError(source, f"{where}[{int(bad[0])}]: d_left and d_right must be positive")
    back = np.flatnonzero(np.diff(out["s_m"]) <= 0)
    if len(back):
        raise TrackError(source, f"{where}[{int(back[0]) + 1}]: s_m does not increase")
    return out


def _normals(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx = np.roll(x, -1) - np.roll(x, 1)
    dy = np.roll(y, -1) - np.roll(y, 1)
    norm = np.hypot(dx, dy)
    if np.any(norm < 1e-9):
        raise ValueError("repeated waypoints")
    return -dy / norm, dx / norm


def _centerline_block(source: str, data: dict[str, Any]) -> list[Any] | None:
    block = data.get("centerline_waypoints")
    if block is None:
        return None
    if not isinstance(block, dict) or not isinstance(block.get("wpnts"), list):
        raise TrackError(source, "'centerline_waypoints' must hold a 'wpnts' list")
    return block["wpnts"]


def load_forzaeth_json(path: str | Path, name: str | None = None) -> Track:
    """Load a ForzaETH ``global_waypoints.json``.

    With ``centerline_waypoints`` the centerline is the file's own: its points, ``kappa_radpm``
    and ``d_left``/``d_right`` (``s_m`` must increase). The optimised racing line
    ``global_traj_wpnts_iqp`` (its curvature, wall distances and ``vx_mps`` profile) is the
    racing-line reference. Without a centerline block the centerline is the middle between
    the racing line's walls, fitted with a smoothing spline.
    """
    path = Path(path)
    source = str(path)
    try:
        data = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise TrackError(source, f"not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except RecursionError:
        raise TrackError(source, "not usable JSON: nested too deeply") from None
    cols = _columns(source, _waypoints(source, data), "global_traj_wpnts_iqp.wpnts")
    x, y, d_left, d_right, speed, kappa = _drop_closing_duplicate(
        cols["x_m"], cols["y_m"], cols["d_left"], cols["d_right"], cols["vx_mps"],
        cols["kappa_radpm"],
    )
    if np.any(speed <= 0):
        raise TrackError(source, "vx_mps must be positive along the racing line")
    raceline = {"raceline_xy": np.column_stack([x, y]), "raceline_speed": speed,
                "raceline_kappa": kappa, "raceline_walls": (d_left, d_right)}
    center_points = _centerline_block(source, data)
    if center_points is not None:
        where = "centerline_waypoints.wpnts"
        c = _columns(source, center_points, where, CENTERLINE_FIELDS)
        cx, cy, cl, cr, ck = _drop_closing_duplicate(
            c["x_m"], c["y_m"], c["d_left"], c["d_right"], c["kappa_radpm"])
        return build_track(name or path.stem, cx, cy, cr, cl, source=source,
                           centerline_kappa=ck, row=lambda i: f"{where}[{i}]", **raceline)
    try:
        nx, ny = _normals(x, y)
    except ValueError as exc:
        raise TrackError(source, str(exc)) from None
    offset = 0.5 * (d_left - d_right)  # centerline = middle between the walls
    half = 0.5 * (d_left + d_right)
    cx, cy = x + offset * nx, y + offset * ny
    return build_track(name or path.stem, cx, cy, half, half, source=source, smooth=True,
                       row=lambda i: f"global_traj_wpnts_iqp.wpnts[{i}]", **raceline)


def load_track_file(path: str | Path) -> Track:
    """Load a track file by extension: ``.csv`` (TUMFTM) or ``.json`` (ForzaETH)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return load_tumftm_csv(path)
    if suffix == ".json":
        return load_forzaeth_json(path)
    raise TrackError(str(path), "unknown track file type (expected .csv or .json)")


def save_tumftm_csv(track: Track, path: str | Path, spacing_m: float = 0.25) -> None:
    """Write the track's centerline and widths as a TUMFTM CSV."""
    line = track.centerline
    s = np.arange(0.0, line.length, spacing_m)
    x, y = line.to_cartesian(s, 0.0)
    rows = [CSV_HEADER]
    for xi, yi, wr, wl in zip(x, y, line.width_right(s), line.width_left(s), strict=True):
        rows.append(f"{xi:.4f},{yi:.4f},{wr:.4f},{wl:.4f}")
    Path(path).write_text("\n".join(rows) + "\n", encoding="utf-8")


def save_forzaeth_json(track: Track, path: str | Path, spacing_m: float = 0.1) -> None:
    """Write the track's racing line, wall distances and speeds as ForzaETH waypoints."""
    line = track.raceline
    s = np.arange(0.0, line.length, spacing_m)
    x, y = line.to_cartesian(s, 0.0)
    wpnts = [
        {
            "id": i,
            "s_m": round(float(si), 4),
            "x_m": round(float(xi), 4),
            "y_m": round(float(yi), 4),
            "d_left": round(float(dl), 4),
            "d_right": round(float(dr), 4),
            "psi_rad": round(float(psi), 5),
            "kappa_radpm": round(float(k), 5),
            "vx_mps": round(float(v), 4),
            "ax_mps2": 0.0,
        }
        for i, (si, xi, yi, dl, dr, psi, k, v) in enumerate(
            zip(
                s, x, y, line.width_left(s), line.width_right(s), line.heading(s),
                line.curvature(s), track.speed_at(s), strict=True,
            )
        )
    ]
    data = {"global_traj_wpnts_iqp": {"header": {"frame_id": "map"}, "wpnts": wpnts}}
    Path(path).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
