"""The robot-state window the decision stage judges, and the features computed from it.

A window follows the LLMxRobot robot-state format: one JSON object per window with

- ``time``          length of the window [s]
- ``data_samples``  number of samples in the window
- ``s_pos``         position along the racing line [m]
- ``d_pos``         lateral deviation from the racing line, left positive [m]
- ``s_speed``       speed along the racing line [m/s]
- ``d_speed``       speed across the racing line [m/s]
- ``d_left``        distance to the left wall [m]
- ``d_right``       distance to the right wall [m]
- ``reversing``, ``crashed``, ``facing_wall``  flags for the window

and, optionally (an addition to the format, see below),

- ``d_race``        lateral deviation from the racing line, left positive [m]

Our ``d_pos`` is measured from the *centerline* (the track's own Frenet frame, as in
``policyllm.sim``); the racing line is a second curve, so its offset travels as ``d_race``. The
LLMxRobot recordings measure ``d_pos`` from the racing line itself, so a file without
``d_race`` uses ``d_pos`` for it (and is written back without it).

A file holds a JSON list of such objects (or one object). Other keys are kept as ``extras`` and
written back unchanged, so files with additional fields still round-trip.

Bad data is never silently used: :meth:`StateWindow.sanitize` drops samples with NaN/inf or
missing (``null``) values, logs what it dropped, and declares the window unusable when too few
samples remain. Features are computed lazily and cached (a window is a few samples long, so plain
Python beats numpy here: the whole point of compiled behaviours is microsecond evaluation).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .features import CHANNELS, FEATURES, FLAGS, OPTIONAL_CHANNELS, sign_changes, sign_steps

__all__ = ["StateFormatError", "SanitizeResult", "StateWindow"]

log = logging.getLogger(__name__)

_REQUIRED = ("time", *CHANNELS, *FLAGS)
_FORMAT_KEYS = frozenset({"time", "data_samples", *CHANNELS, *OPTIONAL_CHANNELS, *FLAGS})


class StateFormatError(ValueError):
    """A state window (or a file of them) does not follow the LLMxRobot format."""


@dataclass(frozen=True)
class SanitizeResult:
    """Outcome of :meth:`StateWindow.sanitize`: the clean window, or why there is none."""

    window: StateWindow | None  # None when the window is unusable
    dropped: tuple[int, ...] = ()  # indices of the samples that were dropped
    problems: tuple[str, ...] = ()  # one sentence per thing found

    @property
    def usable(self) -> bool:
        return self.window is not None


def _as_float(value: Any, where: str) -> float:
    if value is None:
        return math.nan  # a missing sample; sanitize() drops it
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StateFormatError(f"{where}: expected a number, got {value!r}")
    try:
        return float(value)
    except OverflowError:  # a JSON integer beyond the float range
        raise StateFormatError(f"{where}: the number {str(value)[:20]}... is too large") from None


def _as_flag(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    if isinstance(value, list) and all(isinstance(v, bool) for v in value):
        return any(value)  # per-sample flags: the window has the flag when any sample has it
    raise StateFormatError(f"{where}: expected true/false, got {value!r}")


class StateWindow:
    """A short window of the car's state in the Frenet frame of the racing line.

    Channels are tuples of floats (one entry per sample); flags hold for the whole window.
    ``channels`` always holds ``d_race``; ``has_d_race`` says whether it was given.
    Statistics are cached per window, so evaluating many behaviours on it stays cheap.
    """

    __slots__ = (
        "time_s", "channels", "has_d_race", "reversing", "crashed", "facing_wall", "extras",
        "_stats", "_series",
    )

    def __init__(
        self,
        time_s: float,
        channels: Mapping[str, Sequence[float]],
        reversing: bool = False,
        crashed: bool = False,
        facing_wall: bool = False,
        extras: Mapping[str, Any] | None = None,
    ) -> None:
        missing = [name for name in CHANNELS if name not in channels]
        if missing:
            raise StateFormatError(f"missing channel(s): {', '.join(missing)}")
        unknown = [n for n in channels if n not in CHANNELS and n not in OPTIONAL_CHANNELS]
        if unknown:
            raise StateFormatError(f"unknown channel(s): {', '.join(unknown)}")
        self.time_s = float(time_s)  # window length [s]
        self.channels: dict[str, tuple[float, ...]] = {
            name: tuple(float(v) for v in channels[name]) for name in CHANNELS
        }
        self.has_d_race = "d_race" in channels
        self.channels["d_race"] = (
            tuple(float(v) for v in channels["d_race"]) if self.has_d_race
            else self.channels["d_pos"]
        )
        lengths = {name: len(values) for name, values in self.channels.items()}
        if len(set(lengths.values())) != 1:
            raise StateFormatError(
                "channels differ in length: "
                + ", ".join(f"{name}={n}" for name, n in lengths.items())
            )
        if lengths["s_pos"] == 0:
            raise StateFormatError("the window has no samples")
        self.reversing = bool(reversing)
        self.crashed = bool(crashed)
        self.facing_wall = bool(facing_wall)
        self.extras: dict[str, Any] = dict(extras or {})
        self._stats: dict[tuple[str, str], float] = {}  # (feature, reduction) -> value
        self._series: dict[str, tuple[float, ...]] = {}  # derived channel -> samples

    # -- construction and I/O -------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Any, where: str = "window") -> StateWindow:
        """Read one LLMxRobot robot-state object; raises StateFormatError naming the field.

        ``null`` samples become NaN (use :meth:`sanitize` before judging the window).
        """
        if not isinstance(data, Mapping):
            raise StateFormatError(f"{where}: expected a JSON object, got {type(data).__name__}")
        missing = [key for key in _REQUIRED if key not in data]
        if missing:
            raise StateFormatError(f"{where}: missing field(s): {', '.join(missing)}")
        channels: dict[str, list[float]] = {}
        for name in [*CHANNELS, *(n for n in OPTIONAL_CHANNELS if n in data)]:
            raw = data[name]
            if not isinstance(raw, list):
                raise StateFormatError(f"{where}.{name}: expected a list of numbers")
            channels[name] = [_as_float(v, f"{where}.{name}[{i}]") for i, v in enumerate(raw)]
        raw_time = data["time"]
        if isinstance(raw_time, list):  # per-sample time stamps: the window length is the span
            stamps = [_as_float(v, f"{where}.time[{i}]") for i, v in enumerate(raw_time)]
            time_s = (stamps[-1] - stamps[0]) if stamps else math.nan
        else:
            time_s = _as_float(raw_time, f"{where}.time")
        flags = {flag: _as_flag(data[flag], f"{where}.{flag}") for flag in FLAGS}
        extras = {k: v for k, v in data.items() if k not in _FORMAT_KEYS}
        try:
            window = cls(time_s, channels, extras=extras, **flags)
        except StateFormatError as exc:
            raise StateFormatError(f"{where}: {exc}") from None
        declared = data.get("data_samples")
        if declared is not None and declared != window.n:
            log.warning(
                "%s: data_samples says %r but the channels hold %d samples; using %d",
                where, declared, window.n, window.n,
            )
        return window

    def to_dict(self) -> dict[str, Any]:
        """The LLMxRobot robot-state object (extras included)."""
        out: dict[str, Any] = {"time": _round(self.time_s), "data_samples": self.n}
        for name in CHANNELS:
            out[name] = [_round(v) for v in self.channels[name]]
        if self.has_d_race:
            out["d_race"] = [_round(v) for v in self.channels["d_race"]]
        out["reversing"] = self.reversing
        out["crashed"] = self.crashed
        out["facing_wall"] = self.facing_wall
        out.update(self.extras)
        return out

    # -- validation -----------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.channels["s_pos"])

    def is_finite(self) -> bool:
        """True when every sample of every channel and the window length are finite (cached)."""
        cached = self._stats.get(("finite", ""))
        if cached is None:
            # fast path: a sum is finite when every term is (NaN and inf propagate); only when
            # a sum is not finite (bad sample, or an overflow of huge values) look at each one
            cached = float(
                math.isfinite(self.time_s)
                and all(
                    math.isfinite(sum(values)) or all(math.isfinite(v) for v in values)
                    for values in self.channels.values()
                )
            )
            self._stats[("finite", "")] = cached
        return cached == 1.0

    def bad_samples(self) -> list[int]:
        """Indices of samples where some channel is NaN, inf or missing."""
        return [
            i for i in range(self.n)
            if not all(math.isfinite(values[i]) for values in self.channels.values())
        ]

    def sanitize(self, min_samples: int = 2) -> SanitizeResult:
        """Drop samples with NaN/inf/missing values; unusable when < ``min_samples`` remain.

        Every dropped sample and every problem is logged at WARNING level and returned.
        """
        if self.is_finite() and self.time_s >= 0 and self.n >= min_samples:
            return SanitizeResult(self)  # the common case: nothing to drop
        problems: list[str] = []
        if not (math.isfinite(self.time_s) and self.time_s >= 0):
            problems.append(f"time is not a finite, non-negative length: {self.time_s!r}")
        bad = self.bad_samples()
        for i in bad:
            names = [
                name for name, values in self.channels.items() if not math.isfinite(values[i])
            ]
            problems.append(f"sample {i}: non-finite or missing {', '.join(names)}; dropped")
        bad_set = set(bad)
        kept = [i for i in range(self.n) if i not in bad_set]
        window: StateWindow | None = self
        if not (math.isfinite(self.time_s) and self.time_s >= 0):
            window = None
        elif len(kept) < min_samples:
            problems.append(
                f"only {len(kept)} usable sample(s) of {self.n}; at least {min_samples} needed"
            )
            window = None
        elif bad:
            names = [*CHANNELS, "d_race"] if self.has_d_race else list(CHANNELS)
            window = StateWindow(
                self.time_s,
                {name: [self.channels[name][i] for i in kept] for name in names},
                self.reversing, self.crashed, self.facing_wall, self.extras,
            )
        for problem in problems:
            log.warning("state window: %s", problem)
        return SanitizeResult(window, tuple(bad), tuple(problems))

    # -- channels by name (read-only views) ------------------------------------------------
    @property
    def s_pos(self) -> tuple[float, ...]:
        return self.channels["s_pos"]  # [m]

    @property
    def d_pos(self) -> tuple[float, ...]:
        return self.channels["d_pos"]  # [m]

    @property
    def s_speed(self) -> tuple[float, ...]:
        return self.channels["s_speed"]  # [m/s]

    @property
    def d_speed(self) -> tuple[float, ...]:
        return self.channels["d_speed"]  # [m/s]

    @property
    def d_left(self) -> tuple[float, ...]:
        return self.channels["d_left"]  # [m]

    @property
    def d_right(self) -> tuple[float, ...]:
        return self.channels["d_right"]  # [m]

    @property
    def d_race(self) -> tuple[float, ...]:
        return self.channels["d_race"]  # [m]

    # -- features -------------------------------------------------------------------------
    def samples_of(self, feature: str) -> tuple[float, ...]:
        """Per-sample values of a channel feature (``d_pos``, ``abs_wall_diff`` ...)."""
        values = self.channels.get(feature) or self._series.get(feature)
        if values is not None:
            return values
        if feature == "wall_diff":
            values = tuple(
                a - b for a, b in zip(self.channels["d_left"], self.channels["d_right"],
                                      strict=True)
            )
        elif feature.startswith("abs_") and FEATURES.get(feature, None) is not None:
            values = tuple(abs(v) for v in self.samples_of(feature[4:]))
        else:
            raise KeyError(f"unknown channel feature {feature!r}")
        self._series[feature] = values
        return values

    def scalar(self, feature: str) -> float:
        """Value of a one-number-per-window feature (``d_pos_sign_changes``, ``crashed`` ...)."""
        if feature == "d_pos_sign_changes":
            key = (feature, "")
            cached = self._stats.get(key)
            if cached is None:
                cached = float(sign_changes(self.channels["d_pos"]))
                self._stats[key] = cached
            return cached
        if feature == "d_race_sign_changes":
            return float(sign_steps(self.channels["d_race"]))
        if feature == "duration_s":
            return self.time_s
        if feature == "samples":
            return float(self.n)
        if feature in FLAGS:
            return 1.0 if getattr(self, feature) else 0.0
        raise KeyError(f"unknown scalar feature {feature!r}")

    def stat(self, feature: str, reduction: str) -> float:
        """``mean``/``min``/``max``/``last`` of a channel feature; scalars ignore the reduction."""
        key = (feature, reduction)
        cached = self._stats.get(key)
        if cached is not None:
            return cached
        info = FEATURES.get(feature)
        if info is None:
            raise KeyError(f"unknown feature {feature!r}")
        if info.kind == "scalar":
            value = self.scalar(feature)
        else:
            values = self.samples_of(feature)
            if reduction == "mean":
                value = math.fsum(values) / len(values)
            elif reduction == "min":
                value = min(values)
            elif reduction == "max":
                value = max(values)
            elif reduction == "last":
                value = values[-1]
            else:
                raise KeyError(f"unknown reduction {reduction!r} (every/any need a comparison)")
        self._stats[key] = value
        return value

    def features(self) -> dict[str, tuple[float, str]]:
        """The full feature table: ``name.reduction`` → (value, unit), plus scalar features.

        mean/min/max/last of every channel and of its absolute value, the wall difference,
        sign changes of d_pos, the largest |d_pos| (``abs_d_pos.max``) and the flags.
        """
        table: dict[str, tuple[float, str]] = {}
        for name, info in FEATURES.items():
            if info.kind == "scalar":
                table[name] = (self.scalar(name), info.unit)
            else:
                for reduction in ("mean", "min", "max", "last"):
                    table[f"{name}.{reduction}"] = (self.stat(name, reduction), info.unit)
        return table

    def __repr__(self) -> str:
        return (
            f"StateWindow(time_s={self.time_s:g}, samples={self.n}, "
            f"mean s_speed={self.stat('s_speed', 'mean'):.2f} m/s, "
            f"reversing={self.reversing}, crashed={self.crashed})"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StateWindow):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


def _round(value: float) -> float | None:
    if not math.isfinite(value):
        return None  # NaN/inf are not JSON; written as a missing sample
    return round(value, 4)
