"""Generate ``schemas/*.json`` from the typed models; ``--check`` fails when they are stale.

    python -m policyllm.llm.schemas           # rewrite the files
    python -m policyllm.llm.schemas --check   # exit 1 listing stale or missing files
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ..resources import resource_dir
from ..spec import ParameterSpace, default_profile
from .outputs import decision_json_schema, proposal_json_schema

__all__ = ["generated_schemas", "write_schemas", "stale_schemas", "render_schema"]


def generated_schemas(space: ParameterSpace | None = None) -> dict[str, dict[str, Any]]:
    """File name → schema: the decision and both proposal forms of the default space."""
    space = space or default_profile().parameters
    return {
        "decision.json": decision_json_schema(),
        "proposal_numeric.json": proposal_json_schema(space, "numeric"),
        "proposal_levels.json": proposal_json_schema(space, "levels"),
    }


def render_schema(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=False) + "\n"


def write_schemas(directory: Path | None = None) -> list[Path]:
    """Write every generated schema; return the paths written."""
    directory = directory or resource_dir("schemas")
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, schema in generated_schemas().items():
        path = directory / name
        path.write_text(render_schema(schema), encoding="utf-8")
        written.append(path)
    return written


def stale_schemas(directory: Path | None = None) -> list[str]:
    """Names of schema files that are missing or differ from what the models generate."""
    directory = directory or resource_dir("schemas")
    stale = []
    for name, schema in generated_schemas().items():
        path = directory / name
        if not path.is_file() or path.read_text(encoding="utf-8") != render_schema(schema):
            stale.append(name)
    return stale


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if "--check" in args:
        stale = stale_schemas()
        for name in stale:
            print(f"stale: schemas/{name} (run: python -m policyllm.llm.schemas)")
        return 1 if stale else 0
    for path in write_schemas():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
