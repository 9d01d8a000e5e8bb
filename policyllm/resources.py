"""Locate the resource folders (grammars, schemas, memories, examples, built-in profiles).

In a wheel the top-level folders are shipped as ``policyllm/_resources/<name>``; in a source
checkout (editable install) they sit beside the package. Both are found here, so callers never
build paths by hand.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["resource_dir", "builtin_profile_dir", "BUILTIN_PREFIX", "resolve_builtin"]

RESOURCE_NAMES = ("grammars", "schemas", "memories", "examples")
BUILTIN_PREFIX = "builtin:"


def resource_dir(name: str) -> Path:
    """Return the directory of a shipped resource folder (``grammars``, ``schemas`` ...)."""
    if name not in RESOURCE_NAMES:
        raise ValueError(f"unknown resource folder {name!r}; known: {', '.join(RESOURCE_NAMES)}")
    packaged = Path(str(resources.files("policyllm"))) / "_resources" / name
    if packaged.is_dir():
        return packaged
    checkout = Path(__file__).resolve().parent.parent / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(
        f"resource folder {name!r} is missing: looked in {packaged} and {checkout}"
    )


def builtin_profile_dir() -> Path:
    """Directory of the built-in profiles and parameter spaces (inside the package)."""
    return Path(str(resources.files("policyllm"))) / "profiles"


def resolve_builtin(ref: str) -> Path:
    """Turn ``builtin:NAME`` into the path of a shipped file in ``policyllm/profiles``."""
    if not ref.startswith(BUILTIN_PREFIX):
        raise ValueError(f"{ref!r} is not a builtin reference")
    name = ref[len(BUILTIN_PREFIX):]
    if not name.endswith((".yaml", ".yml")):
        name = name + ".yaml"
    return builtin_profile_dir() / name
