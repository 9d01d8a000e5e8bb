"""Expand the template families into wordings and split them by family.

Every wording carries its family, its split, what it means (target behaviour with values, the
MPC memory that serves it and the values the memory's ``from_instruction`` moves take) and the
slots a correct reading finds. Splits are by family. The test families are fixed by name
(:data:`~.families.LOCKED_TEST_FAMILIES`, written before anything was measured on them); within
each target, the other families are put in a fixed pseudo-random order (seeded by the target's
name), the first two are ``dev`` and the rest ``train``. The test families are locked:
:func:`lock_hash` is the SHA-256 of their templates, and a unit test fails when they change.
"""

from __future__ import annotations

import hashlib
import json
import random
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ..spec import ParameterSpace, builtin_parameter_space
from .families import FAMILIES, FILLERS, Family

__all__ = ["Split", "Wording", "family_splits", "generate_wordings", "write_wordings",
           "lock_hash", "REVERSE_DEFAULT_MPS", "WORDINGS_PER_FAMILY"]

Split = Literal["train", "dev", "test"]
WORDINGS_PER_FAMILY = 34
TYPO_RATE = 0.08  # share of wordings with one typo
REVERSE_DEFAULT_MPS = -1.0  # [m/s] what "reverse" with no number means (the reverse memory)

_WORDS = {0: "zero", 1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six",
          7: "seven", 8: "eight", 9: "nine", 10: "ten"}
_SPEED_UNITS = ("m/s", "m/s", "m/s", "meters per second", "metres per second", "mps")
_SPEED_WORD_UNITS = ("meters per second", "metres per second", "m/s")
_DIST_UNITS = ("m", "m", "metres", "meters")


class Wording(BaseModel):
    """One generated instruction and what it means."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    text: str
    family: str
    split: Split
    behaviour: str | None = Field(description="library behaviour meant; None: unmatched")
    values: dict[str, float] = Field(default_factory=dict, description="behaviour parameters")
    memory: str | None = Field(None, description="the MPC memory that serves it")
    memory_values: dict[str, float] = Field(
        default_factory=dict, description="numbers for the memory's from_instruction moves")
    slots: dict[str, Any] = Field(default_factory=dict, description="what the words say")
    typo: bool = False


def _digits(value: float) -> str:
    return f"{value:g}"


def _in_words(value: float) -> str:
    whole = int(value)
    if value == whole:
        return _WORDS[whole]
    decimals = f"{value:g}".split(".")[1]
    return f"{_WORDS[whole]} point " + " ".join(_WORDS[int(c)] for c in decimals)


def _speed(value: float, rng: random.Random) -> str:
    unit = rng.choice(_SPEED_UNITS)
    if unit == "m/s" and rng.random() < 0.3:
        return f"{_digits(value)}m/s"
    return f"{_digits(value)} {unit}"


def _distance(value: float, rng: random.Random) -> str:
    style = rng.random()
    if style < 0.15 and value == 0.5:
        return "half a metre"
    if style < 0.3:
        return f"{round(value * 100):d} cm"
    return f"{_digits(value)} {rng.choice(_DIST_UNITS)}"


def _typo(text: str, rng: random.Random) -> str:
    words = text.split(" ")
    long = [i for i, w in enumerate(words) if len(w) >= 5 and w.isalpha()]
    if not long:
        return text
    i = rng.choice(long)
    w = words[i]
    j = rng.randrange(1, len(w) - 1)
    kind = rng.randrange(3)
    if kind == 0:
        w = w[:j] + w[j + 1] + w[j] + w[j + 2:]
    elif kind == 1:
        w = w[:j] + w[j + 1:]
    else:
        w = w[:j] + w[j] + w[j:]
    words[i] = w
    return " ".join(words)


def _fill(template: str, family: Family, rng: random.Random) -> tuple[str, list[float], list[float]]:
    speeds: list[float] = []
    distances: list[float] = []
    text = template
    for key in ("please", "car", "go"):
        while "{" + key + "}" in text:
            text = text.replace("{" + key + "}", rng.choice(FILLERS[key]), 1)
    if family.speeds:
        if "{v2" in text:
            pairs = list(zip(family.speeds[::2], family.speeds[1::2], strict=True))
            low, high = rng.choice(pairs)
            speeds = [low, high]
        else:
            speeds = [rng.choice(family.speeds)]
        first = speeds[0]
        text = (text.replace("{vn}", _digits(first))
                .replace("{vw}", f"{_in_words(first)} {rng.choice(_SPEED_WORD_UNITS)}")
                .replace("{vc}", f"{_digits(first).replace('.', ',')} m/s")
                .replace("{k}", _digits(round(first * 3.6, 2)))
                .replace("{v}", _speed(first, rng)))
        if len(speeds) == 2:
            text = (text.replace("{v2w}", f"{_in_words(speeds[1])} "
                                          f"{rng.choice(_SPEED_WORD_UNITS)}")
                    .replace("{v2}", _speed(speeds[1], rng)))
    if family.distances:
        distances = [rng.choice(family.distances)]
        text = text.replace("{d}", _distance(distances[0], rng))
    return " ".join(text.split()), speeds, distances


def _targets(family: Family, speeds: list[float], distances: list[float], speed_upper: str
             ) -> tuple[dict[str, float], dict[str, float]]:
    """The behaviour's values and the memory's ``from_instruction`` numbers; ``speed_upper`` is
    the parameter bound to the MPC's upper speed bound (the one the speed memories move)."""
    values: dict[str, float] = {}
    memory_values: dict[str, float] = {}
    if family.behaviour in ("faster_than", "slower_than", "drive_at"):
        values = {"speed": speeds[0]}
    elif family.behaviour == "speed_between":
        values = {"low": min(speeds), "high": max(speeds)}
    elif family.behaviour == "wall_distance":
        values = {"distance": distances[0]}
    if family.memory == "reverse":
        memory_values = {speed_upper: -abs(speeds[0]) if speeds else REVERSE_DEFAULT_MPS}
    elif family.memory in ("reference_speed", "slower") and speeds:
        memory_values = {speed_upper: max(speeds)}
    return values, memory_values


def family_splits(families: Sequence[Family] = FAMILIES) -> dict[str, Split]:
    """Family id -> split: a family with a fixed ``split`` (the locked test families) keeps it;
    of the others, per target, the first two of a seeded order are dev and the rest train.
    Family ids must be unique (ValueError otherwise)."""
    groups: dict[str, list[Family]] = {}
    out: dict[str, Split] = {}
    ids = [family.id for family in families]
    if len(set(ids)) != len(ids):  # a repeated id would take the other family's split
        raise ValueError("family ids repeat: "
                         + ", ".join(sorted({i for i in ids if ids.count(i) > 1})))
    for family in families:
        if family.split is not None:
            if family.split not in ("train", "dev", "test"):
                raise ValueError(f"family {family.id}: unknown split {family.split!r}")
            out[family.id] = family.split  # type: ignore[assignment]
            continue
        groups.setdefault(family.behaviour or "unmatched", []).append(family)
    for name, members in groups.items():
        order = list(members)
        random.Random(zlib.crc32(name.encode())).shuffle(order)
        for position, family in enumerate(order):
            out[family.id] = "dev" if position < 2 else "train"
    return out


def lock_hash(families: Sequence[Family] = FAMILIES) -> str:
    """SHA-256 over the test families' ids, targets and templates."""
    splits = family_splits(families)
    locked = [[f.id, f.behaviour, f.memory, list(f.templates), f.speeds, f.distances]
              for f in families if splits[f.id] == "test"]
    return hashlib.sha256(json.dumps(locked, sort_keys=True).encode()).hexdigest()


def generate_wordings(splits: Iterable[Split] | None = None, seed: int = 0,
                      per_family: int = WORDINGS_PER_FAMILY,
                      space: ParameterSpace | None = None) -> list[Wording]:
    """Every wording of every family (or only those of ``splits``), deterministic in ``seed``;
    ``memory_values`` are keyed by the parameter ``space`` (default: the built-in one) binds to
    the MPC's upper speed bound."""
    speed_upper = (space or builtin_parameter_space()).slot("speed_upper")
    wanted = set(splits) if splits is not None else {"train", "dev", "test"}
    assignment = family_splits()
    out: list[Wording] = []
    for family in FAMILIES:
        split = assignment[family.id]
        if split not in wanted:
            continue
        rng = random.Random(f"{seed}:{family.id}")
        seen: set[str] = set()
        for _ in range(per_family * 12):
            if len(seen) >= per_family:
                break
            template = rng.choice(family.templates)
            text, speeds, distances = _fill(template, family, rng)
            typo = rng.random() < TYPO_RATE
            if typo:
                text = _typo(text, rng)
            text = text.strip(" ,")
            text = text[:1].upper() + text[1:]
            if text.lower() in seen:
                continue
            seen.add(text.lower())
            values, memory_values = _targets(family, speeds, distances, speed_upper)
            slots = {k: v for k, v in family.slots.items() if v is not None}
            if speeds:
                slots["speeds_mps"] = [-abs(s) if family.memory == "reverse" and "-" in text
                                       else s for s in speeds]
            if distances:
                slots["distances_m"] = distances
            out.append(Wording(text=text, family=family.id, split=split,
                               behaviour=family.behaviour, values=values,
                               memory=family.memory, memory_values=memory_values,
                               slots=slots, typo=typo))
    return out


def write_wordings(out_dir: str | Path, seed: int = 0) -> dict[str, Any]:
    """Write ``train.jsonl``, ``dev.jsonl``, ``test.jsonl`` and ``manifest.json``."""
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    wordings = generate_wordings(seed=seed)
    counts: dict[str, int] = {}
    families: dict[str, list[str]] = {"train": [], "dev": [], "test": []}
    for split in ("train", "dev", "test"):
        items = [w for w in wordings if w.split == split]
        counts[split] = len(items)
        families[split] = sorted({w.family for w in items})
        with (directory / f"{split}.jsonl").open("w", encoding="utf-8") as handle:
            for item in items:
                handle.write(item.model_dump_json() + "\n")
    manifest = {"seed": seed, "wordings": len(wordings), "counts": counts,
                "families": {k: len(v) for k, v in families.items()},
                "family_ids": families, "test_lock": lock_hash()}
    (directory / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n",
                                             encoding="utf-8")
    return manifest
