"""Sweeps: a YAML spec -> the product of its axes as episodes -> one results table.

A spec (:class:`SweepSpec`) lists profiles, models (with optional adapters), tracks,
instructions and seeds; every combination is one :class:`~policyllm.scale.episode.Episode`,
numbered in the order of the product (profiles outermost, seeds innermost). The table has one
row per episode, sorted by index, with the episode's axes, its result (or ``failed`` and the
error) and its timing columns; it is written as Parquet, CSV and JSON, with a summary plot.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .episode import (
    ControlWorker,
    Episode,
    ModelChoice,
    control_instruction,
    control_instruction_ids,
)
from .runner import EpisodeOutcome

__all__ = ["SweepSpec", "SweepSpecError", "load_sweep_spec", "sweep_episodes", "results_table",
           "write_results", "plot_summary", "equal_tables"]


class SweepSpecError(ValueError):
    """A sweep spec that cannot be read or is invalid (the message lists every problem)."""


class SweepSpec(BaseModel):
    """The axes of a sweep (each a list; the sweep is their product)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field("sweep", min_length=1, max_length=80)
    evaluation: Literal["control"] = "control"
    profiles: list[str | None] = Field(default_factory=lambda: [None], min_length=1)
    models: list[ModelChoice] = Field(
        default_factory=lambda: [ModelChoice(label="smollm2")], min_length=1)
    tracks: list[str] = Field(default_factory=lambda: ["oval", "twisty", "hairpin"], min_length=1)
    instructions: list[str] | Literal["all"] = "all"  # control instruction ids, e.g. E_V/2
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    form: Literal["numeric", "levels"] | None = None  # None: each profile's
    top_k: int | None = Field(None, ge=0, le=50)  # None: each profile's (k = 0: no RAG)
    seconds: float = Field(15.0, ge=1.0, le=600.0)  # simulated seconds per run [s]
    # MPC solver of the runs (None: each profile's); fatrop has no wall-time cap, so its rows
    # do not depend on the machine's load (rti's cold start is capped at 35 ms of wall time)
    mpc_solver: Literal["rti", "fatrop", "ipopt", "sqp_qrqp"] | None = None

    @field_validator("instructions")
    @classmethod
    def _known_instructions(cls, value: list[str] | str) -> list[str] | str:
        if value != "all":
            for item in value:
                control_instruction(item)  # ValueError names the valid ids
        return value

    @field_validator("models")
    @classmethod
    def _unique_labels(cls, value: list[ModelChoice]) -> list[ModelChoice]:
        labels = [m.label for m in value]
        if len(set(labels)) != len(labels):
            raise ValueError(f"model labels must be unique, got {labels}")
        return value

    def instruction_ids(self) -> list[str]:
        return control_instruction_ids() if self.instructions == "all" else list(self.instructions)


def load_sweep_spec(path: Path) -> SweepSpec:
    """Read and validate a sweep YAML; relative profile and model paths resolve against it."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise SweepSpecError(f"{path}: cannot read: {exc}") from None
    if not isinstance(data, dict):
        raise SweepSpecError(f"{path}: a sweep spec is a mapping, got {type(data).__name__}")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}"
                             for e in exc.errors())
        raise SweepSpecError(f"{path}: {problems}") from None
    base = path.parent
    profiles = [str((base / p).resolve()) if p and not p.startswith("builtin:")
                and not Path(p).is_absolute() else p for p in spec.profiles]
    models = [m.model_copy(update={k: str((base / v).resolve()) for k in ("model", "adapter")
                                   if (v := getattr(m, k)) and _is_relative_file(base, v)})
              for m in spec.models]
    return spec.model_copy(update={"profiles": profiles, "models": models})


def _is_relative_file(base: Path, value: str) -> bool:
    return not Path(value).is_absolute() and (base / value).is_file()


def sweep_episodes(spec: SweepSpec) -> list[Episode]:
    """The product of the spec's axes, numbered in order."""
    product = itertools.product(spec.profiles, spec.models, spec.tracks, spec.instruction_ids(),
                                spec.seeds)
    return [Episode(index=i, profile=profile, model=model, track=track, instruction=instruction,
                    seed=seed, form=spec.form, top_k=spec.top_k, seconds=spec.seconds,
                    mpc_solver=spec.mpc_solver)
            for i, (profile, model, track, instruction, seed) in enumerate(product)]


def worker_factory(spec: SweepSpec) -> type[ControlWorker]:
    """The worker class that runs the spec's evaluation (built once per process or actor)."""
    return ControlWorker


def results_table(outcomes: Sequence[EpisodeOutcome]) -> list[dict[str, Any]]:
    """One flat row per episode, by index: axes, result (or the failure), attempts."""
    rows = []
    for outcome in outcomes:
        episode: Episode = outcome.episode
        row: dict[str, Any] = {
            "index": episode.index, "profile": episode.profile or "builtin:default",
            "model": episode.model.label, "backend": episode.model.backend,
            "adapter": episode.model.adapter, "track": episode.track,
            "instruction": episode.instruction, "seed": episode.seed,
            "seconds": episode.seconds, "failed": outcome.failed, "error": outcome.error,
            "attempts": outcome.attempts,
        }
        row.update(outcome.row or {})
        rows.append(row)
    return rows


def equal_tables(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]],
                 ignore: Sequence[str]) -> bool:
    """Rows equal in order and value, NaN equal to NaN, columns in ``ignore`` skipped."""
    if len(a) != len(b):
        return False
    for row_a, row_b in zip(a, b, strict=True):
        keys = (set(row_a) | set(row_b)) - set(ignore)
        for key in keys:
            x, y = row_a.get(key), row_b.get(key)
            if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
                continue
            if x != y:
                return False
    return True


def write_results(rows: Sequence[dict[str, Any]], out_dir: Path, name: str,
                  meta: dict[str, Any]) -> dict[str, Path]:
    """``NAME.parquet`` and ``NAME.csv`` (pyarrow), ``NAME.json`` (rows + meta)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    out_dir.mkdir(parents=True, exist_ok=True)
    columns: dict[str, list[Any]] = {}
    for row in rows:
        for key in row:
            columns.setdefault(key, [])
    for key in columns:
        columns[key] = [row.get(key) for row in rows]
    table = pa.table(columns)
    paths = {"parquet": out_dir / f"{name}.parquet", "csv": out_dir / f"{name}.csv",
             "json": out_dir / f"{name}.json"}
    pq.write_table(table, paths["parquet"])
    pa_csv.write_csv(table, paths["csv"])
    from ..cli.common import to_jsonable

    paths["json"].write_text(json.dumps(to_jsonable({**meta, "rows": list(rows)}), indent=2)
                             + "\n", encoding="utf-8")
    return paths


def plot_summary(rows: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Mean improvement [%] per (model, track) and case, one bar group per track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ok = [r for r in rows if not r["failed"]]
    models = list(dict.fromkeys(r["model"] for r in rows))
    tracks = list(dict.fromkeys(r["track"] for r in rows))
    cases = list(dict.fromkeys(r.get("case") for r in ok)) or ["-"]
    fig, axes = plt.subplots(1, len(tracks), figsize=(4.5 * len(tracks), 3.8), sharey=True,
                             squeeze=False)
    width = 0.8 / max(len(models), 1)
    for ax, track in zip(axes[0], tracks, strict=True):
        for m, model in enumerate(models):
            means = []
            for case in cases:
                values = [r["improvement_pct"] for r in ok if r["track"] == track
                          and r["model"] == model and r.get("case") == case
                          and math.isfinite(r["improvement_pct"])]
                means.append(float(np.mean(values)) if values else 0.0)
            ax.bar(np.arange(len(cases)) + m * width, means, width, label=model)
        failed = sum(r["failed"] for r in rows if r["track"] == track)
        ax.set_title(f"{track}" + (f" ({failed} failed)" if failed else ""))
        ax.set_xticks(np.arange(len(cases)) + width * (len(models) - 1) / 2, cases)
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("mean RMSE improvement over defaults [%]")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
