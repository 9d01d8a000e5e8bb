"""PNG plots of a closed-loop run (matplotlib, Agg canvas; no display needed).

Left: the track (walls, centerline, racing line) and the driven path coloured by speed, with
optional markers (e.g. "parameter set committed here"). Right: speed and lateral offset to the
centerline over the distance travelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..sim.loop import Trajectory
from ..sim.track import Track

__all__ = ["Marker", "plot_track", "plot_run", "markers_from_changes"]


@dataclass(frozen=True)
class Marker:
    """A point to mark on the plots: by centerline arc length ``s_m`` or by ``xy`` [m]."""

    s_m: float | None = None
    xy: tuple[float, float] | None = None
    label: str = ""

    def position(self, track: Track) -> tuple[float, float]:
        if self.xy is not None:
            return float(self.xy[0]), float(self.xy[1])
        if self.s_m is None:
            raise ValueError("a marker needs s_m or xy")
        x, y = track.to_cartesian(self.s_m, 0.0)
        return float(x), float(y)


def markers_from_changes(trajectory: Trajectory) -> list[Marker]:
    """One marker per parameter change recorded in a run."""
    return [
        Marker(xy=(c.x, c.y), label=f"t={c.time:.1f}s") for c in trajectory.changes
    ]


def _draw_track(ax, track: Track) -> None:
    left, right = track.walls()
    if track.wall_clip.points:  # the data's walls where the inner walls were clipped
        for i, wall in enumerate(track.walls(original=True)):
            closed = np.vstack([wall, wall[:1]])
            ax.plot(closed[:, 0], closed[:, 1], ":", color="tab:orange", linewidth=0.9,
                    label="walls as given" if i == 0 else None)
    for i, wall in enumerate((left, right)):
        closed = np.vstack([wall, wall[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="black", linewidth=1.2,
                label=f"walls (clipped at {track.wall_clip.points} points)"
                if i == 0 and track.wall_clip.points else None)
    c, r = track.centerline, track.raceline
    ax.plot(np.append(c.x, c.x[0]), np.append(c.y, c.y[0]), "--", color="0.55",
            linewidth=0.8, label="centerline")
    ax.plot(np.append(r.x, r.x[0]), np.append(r.y, r.y[0]), color="tab:red",
            linewidth=0.8, alpha=0.8, label="racing line")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_track(track: Track, path: str | Path) -> Path:
    """Plot a track alone (walls, centerline, racing line coloured by reference speed)."""
    fig = Figure(figsize=(8, 6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_track(ax, track)
    sc = ax.scatter(track.raceline.x, track.raceline.y, c=track.v_ref, s=3, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="reference speed [m/s]")
    ax.set_title(f"{track.name}: {track.length:.1f} m")
    ax.legend(loc="upper right", fontsize=8)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def plot_run(
    track: Track,
    trajectory: Trajectory,
    path: str | Path,
    *,
    markers: Sequence[Marker | float | tuple[float, float]] | None = None,
    title: str | None = None,
) -> Path:
    """Plot a run: map with path coloured by speed; speed and lateral offset over distance.

    ``markers`` may be :class:`Marker` objects, centerline arc lengths [m] or (x, y) points;
    by default the run's recorded parameter changes are marked.
    """
    marks = _as_markers(markers) if markers is not None else markers_from_changes(trajectory)
    st = trajectory.states
    fig = Figure(figsize=(15, 7), dpi=100)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.3, 1.0])
    ax_map = fig.add_subplot(grid[:, 0])
    _draw_track(ax_map, track)
    sc = ax_map.scatter(st["x"], st["y"], c=st["v"], s=2, cmap="viridis", zorder=3)
    fig.colorbar(sc, ax=ax_map, label="speed [m/s]", shrink=0.8)
    crash = np.flatnonzero(st["crashed"])
    if len(crash):
        ax_map.plot(st["x"][crash[0]], st["y"][crash[0]], "x", color="red", markersize=12,
                    markeredgewidth=3, label="crash", zorder=5)
    for mark in marks:
        mx, my = mark.position(track)
        ax_map.plot(mx, my, "v", color="tab:orange", markersize=9, zorder=6)
        if mark.label:
            ax_map.annotate(mark.label, (mx, my), textcoords="offset points", xytext=(4, 6),
                            fontsize=7, color="tab:orange")
    ax_map.legend(loc="upper right", fontsize=8)
    ax_map.set_title(title or f"{track.name}: {trajectory.laps_completed} lap(s), "
                              f"{'crash' if trajectory.crashed else 'no crash'}")

    distance = trajectory.progress_m
    ax_v = fig.add_subplot(grid[0, 1])
    ax_v.plot(distance, st["v"], color="tab:blue", linewidth=1.0, label="speed")
    control_distance = np.interp(trajectory.control_time, st["time"], distance)
    ax_v.plot(control_distance, trajectory.v_ref, color="0.4", linewidth=0.8, linestyle="--",
              label="v_ref")
    ax_v.set_ylabel("speed [m/s]")
    ax_v.legend(loc="lower right", fontsize=8)
    ax_v.grid(alpha=0.3)
    ax_d = fig.add_subplot(grid[1, 1], sharex=ax_v)
    ax_d.plot(distance, st["d_pos"], color="tab:green", linewidth=1.0, label="d to centerline")
    s_samples = st["s_pos"]
    ax_d.plot(distance, track.centerline.width_left(s_samples), color="black", linewidth=0.8)
    ax_d.plot(distance, -track.centerline.width_right(s_samples), color="black", linewidth=0.8,
              label="walls")
    ax_d.set_xlabel("distance travelled along the centerline [m]")
    ax_d.set_ylabel("lateral offset [m]")
    ax_d.legend(loc="lower right", fontsize=8)
    ax_d.grid(alpha=0.3)
    for mark in marks:
        time_index = _nearest_sample(track, trajectory, mark)
        for ax in (ax_v, ax_d):
            ax.axvline(distance[time_index], color="tab:orange", linewidth=0.8, alpha=0.8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _as_markers(items: Sequence[Marker | float | tuple[float, float]]) -> list[Marker]:
    out: list[Marker] = []
    for item in items:
        if isinstance(item, Marker):
            out.append(item)
        elif isinstance(item, int | float):
            out.append(Marker(s_m=float(item)))
        else:
            x, y = item
            out.append(Marker(xy=(float(x), float(y))))
    return out


def _nearest_sample(track: Track, trajectory: Trajectory, mark: Marker) -> int:
    mx, my = mark.position(track)
    st = trajectory.states
    return int(np.argmin((st["x"] - mx) ** 2 + (st["y"] - my) ** 2))
