"""Run and track plots are written as PNG files."""

from __future__ import annotations

from pathlib import Path

from policyllm.eval.plots import Marker, plot_run, plot_track
from policyllm.sim import get_track, simulate

PNG = b"\x89PNG\r\n\x1a\n"


def test_plot_run_writes_a_png_with_markers(tmp_path: Path) -> None:
    track = get_track("oval")
    trajectory = simulate(track=track, laps=None, seconds=2.0)
    out = plot_run(track, trajectory, tmp_path / "sub" / "run.png",
                   markers=[3.0, (0.0, -4.5), Marker(s_m=10.0, label="commit")])
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 20_000


def test_plot_track(tmp_path: Path) -> None:
    out = plot_track(get_track("twisty"), tmp_path / "twisty.png")
    assert out.read_bytes().startswith(PNG)
