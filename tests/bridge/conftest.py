"""The bridge tests reuse the stage tests' fakes (a word-count embedder, scripted replies)."""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
for folder in (_HERE, _HERE.parent / "stages"):
    if str(folder) not in sys.path:
        sys.path.append(str(folder))
