"""Find a track by built-in name (``oval``, ``twisty``, ``hairpin``) or by file path."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from .builtin_tracks import BUILTIN_TRACKS, make_builtin
from .track import Track, TrackError
from .track_io import load_track_file

__all__ = ["get_track", "list_tracks", "DEFAULT_TRACK"]

DEFAULT_TRACK = "twisty"
_PREFIX = "builtin:"


def list_tracks() -> list[str]:
    """Names of the built-in tracks."""
    return list(BUILTIN_TRACKS)


@cache
def _builtin(name: str) -> Track:
    return make_builtin(name)


def get_track(name_or_path: str | Path | None = None) -> Track:
    """A built-in track by name (also ``builtin:NAME``), or a CSV/JSON track file.

    ``None`` gives :data:`DEFAULT_TRACK`. Built-in tracks are built once and shared: treat
    them as read-only.
    """
    if name_or_path is None:
        return _builtin(DEFAULT_TRACK)
    text = str(name_or_path)
    name = text[len(_PREFIX):] if text.startswith(_PREFIX) else text
    if name in BUILTIN_TRACKS:
        return _builtin(name)
    path = Path(text).expanduser()
    if path.suffix.lower() in {".csv", ".json"} or path.exists():
        return load_track_file(path)
    raise TrackError(
        text, f"no such built-in track (known: {', '.join(BUILTIN_TRACKS)}) and not a track file"
    )
