"""Labelled decision datasets generated in the simulator, in the LLMxRobot robot-state format.

A scripted line-following controller drives the simulated car (``policyllm.sim``) through one
situation per run — standing still, reversing, driving forward at some speed, weaving, hugging
the left or right wall, holding the centerline, following the racing line, crashing into a
wall — and one window of 1–5 s in 4–13 samples is cut from each run, as in the paper's data.

Files: ``DIR/<situation>.json`` (a JSON list of robot-state objects each) and
``DIR/manifest.json`` (seed, counts, and how often each paper instruction holds). Windows carry
two extra fields, ``situation`` and ``track``, for error analysis; labels are not stored: the
evaluation computes them with :mod:`policyllm.eval.checks`, so any directory of LLMxRobot files
can be evaluated the same way.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..sim.builtin_tracks import BUILTIN_TRACKS, make_builtin
from ..sim.track import Track
from ..sim.vehicle import CarState, Command, StartPose, Vehicle, VehicleParams
from ..state import StateFormatError, StateWindow, read_windows, write_windows
from .checks import PAPER_CHECKS

__all__ = [
    "SITUATIONS",
    "MANIFEST_NAME",
    "DatasetSummary",
    "DatasetFile",
    "generate_windows",
    "write_dataset",
    "read_dataset",
]

# situation -> share of the windows (forward driving covers many speeds, so it gets two)
SITUATIONS: dict[str, int] = {
    "stopped": 1,
    "reversing": 1,
    "forward": 2,
    "oscillating": 1,
    "left_wall": 1,
    "right_wall": 1,
    "centerline": 1,
    "racing_line": 1,
    "crashed": 1,
}
MANIFEST_NAME = "manifest.json"
CONTROL_DT_S = 0.05  # [s] the scripted controller runs at 20 Hz
WARMUP_S = 3.0  # [s] time for the car to settle into the situation before a window starts
WINDOW_S = (1.0, 5.0)  # [s] window length range
WINDOW_SAMPLES = (4, 13)  # samples per window


# ------------------------------------------------------------------ the scripted controller
@dataclass
class _Plan:
    """What the car should do in one run: a lateral target and a speed target over time."""

    situation: str
    track: str
    start: StartPose
    speed: Callable[[float, float], float]  # (t [s], s [m]) -> target speed [m/s]
    offset: Callable[[float, float], float]  # (t [s], s [m]) -> target centerline offset [m]
    duration_s: float
    stop_after_crash_s: float | None = None  # crashed runs: keep recording this long after
    keepout_m: float = 0.2  # [m] closest the car's centre is steered to a wall


def _command(track: Track, car: CarState, v_target: float, d_target: float,
             wheelbase_m: float) -> Command:
    """Frenet line following: steer the heading error toward the one that closes the lateral
    gap, with the curvature feed-forward; works forwards and backwards."""
    center = track.centerline
    kappa = float(center.curvature(car.s_pos))
    heading_error = center.heading_error(car.s_pos, car.yaw)
    direction = 1.0 if v_target >= 0 else -1.0
    wanted = direction * math.atan(1.5 * (d_target - car.d_pos))  # [rad]
    v_eff = direction * max(abs(car.v), 0.3)  # [m/s]
    tan_steer = (wheelbase_m * kappa * math.cos(heading_error) / max(1.0 - kappa * car.d_pos, 0.2)
                 - wheelbase_m * 2.5 * (heading_error - wanted) / v_eff)
    accel = min(max(2.0 * (v_target - car.v), -4.0), 3.0)  # [m/s^2]
    return Command(math.atan(tan_steer), accel)


@lru_cache(maxsize=8)
def _track(name: str) -> Track:
    return make_builtin(name)


@lru_cache(maxsize=8)
def _raceline_offset(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The racing line as centerline offsets: (s grid [m], d [m]) sorted by s."""
    track = _track(name)
    line = track.raceline
    s, d = track.centerline.to_frenet_many(line.x, line.y)
    order = np.argsort(s)
    return s[order], d[order]


def _offset_of_raceline(name: str, s: float) -> float:
    grid, d = _raceline_offset(name)
    length = _track(name).length
    return float(np.interp(s % length, grid, d, period=length))


def _plan(situation: str, track_name: str, rng: np.random.Generator) -> _Plan:
    track = _track(track_name)
    s0 = float(rng.uniform(0.0, track.length))
    w_left = float(track.centerline.width_left(s0))
    w_right = float(track.centerline.width_right(s0))
    half = min(w_left, w_right)
    inner = max(half - 0.4, 0.05)  # lateral room for targets away from the walls [m]

    def const(value: float) -> Callable[[float, float], float]:
        return lambda t, s: value

    def wall_left(margin: float) -> Callable[[float, float], float]:
        return lambda t, s: float(track.centerline.width_left(s)) - margin

    def wall_right(margin: float) -> Callable[[float, float], float]:
        return lambda t, s: -float(track.centerline.width_right(s)) + margin

    duration = WARMUP_S + WINDOW_S[1] + 0.5
    if situation == "stopped":
        d0 = float(rng.uniform(-inner, inner))
        rolling = rng.random() < 0.3  # some runs come to a stop from a slow roll
        v0 = float(rng.uniform(0.3, 1.5)) if rolling else 0.0
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, v0), const(0.0), const(d0),
                     duration)
    if situation == "reversing":
        d0 = float(rng.uniform(-inner, inner))
        v = float(rng.uniform(-2.0, -0.2))
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, 0.0), const(v), const(d0),
                     duration)
    if situation == "forward":
        v = float(rng.choice([0.3, 0.8, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0]))
        v *= float(rng.uniform(0.9, 1.1))
        d0 = float(rng.uniform(-inner, inner))
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, v), const(v), const(d0),
                     duration)
    if situation == "oscillating":
        amplitude = float(rng.uniform(0.15, max(min(0.8, inner + 0.2), 0.2)))
        freq = float(rng.uniform(0.25, 1.0))  # [Hz]
        phase = float(rng.uniform(0, 2 * math.pi))
        v = float(rng.uniform(1.0, 4.0))

        def weave(t: float, s: float) -> float:
            return amplitude * math.sin(2 * math.pi * freq * t + phase)

        return _Plan(situation, track_name, StartPose(s0, 0.0, 0.0, v), const(v), weave,
                     duration)
    if situation in ("left_wall", "right_wall"):
        margin = float(rng.uniform(0.2, 0.55))  # [m] centre of the car to the wall
        v = float(rng.uniform(0.5, 4.0))
        target = wall_left(margin) if situation == "left_wall" else wall_right(margin)
        d0 = target(0.0, s0)
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, v), const(v), target,
                     duration)
    if situation == "centerline":
        d0 = float(rng.choice([0.0, 0.05, -0.05, 0.1, -0.1, 0.2, -0.2]))
        v = float(rng.uniform(0.5, 5.0))
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, v), const(v), const(d0),
                     duration)
    if situation == "racing_line":
        shift = float(rng.choice([0.0, 0.0, 0.0, 0.1, -0.1, 0.25, -0.25, 0.45, -0.45]))
        scale = float(rng.uniform(0.4, 0.8))

        def on_line(t: float, s: float) -> float:
            return _offset_of_raceline(track_name, s) + shift

        def line_speed(t: float, s: float) -> float:
            s_race, _ = track.raceline.to_frenet(*map(float, track.centerline.position(s)))
            return scale * float(track.speed_at(s_race))

        d0 = on_line(0.0, s0)
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, line_speed(0.0, s0)),
                     line_speed, on_line, duration, keepout_m=0.35)
    if situation == "crashed":
        side = 1.0 if rng.random() < 0.5 else -1.0
        v = float(rng.uniform(1.0, 3.5))
        d0 = float(rng.uniform(-inner, inner))
        return _Plan(situation, track_name, StartPose(s0, d0, 0.0, v), const(v),
                     const(side * (half + 1.0)), 12.0,
                     stop_after_crash_s=float(rng.uniform(2.5, WINDOW_S[1] + 1.0)))
    raise ValueError(f"unknown situation {situation!r}; known: {', '.join(SITUATIONS)}")


def _drive(plan: _Plan, seed: int) -> list[CarState]:
    """Run the plan in the simulator; the states every 10 ms."""
    params = VehicleParams(accel_noise_std=0.15, steer_noise_std=0.005, seed=seed)
    car = Vehicle(_track(plan.track), params, plan.start)
    states = [car.state]
    crash_time: float | None = None
    center = car.track.centerline
    while car.time < plan.duration_s:
        state = car.state
        target = plan.offset(state.time, state.s_pos)
        if plan.stop_after_crash_s is None:  # stay off the walls unless crashing is the plan
            room_left = float(center.width_left(state.s_pos)) - plan.keepout_m
            room_right = float(center.width_right(state.s_pos)) - plan.keepout_m
            target = min(max(target, -room_right), room_left)
        cmd = _command(car.track, state, plan.speed(state.time, state.s_pos), target,
                       params.wheelbase_m)
        car.command(cmd)
        states += car.advance(CONTROL_DT_S)
        if plan.stop_after_crash_s is not None and car.state.crashed:
            if crash_time is None:
                crash_time = car.time
            if car.time >= crash_time + plan.stop_after_crash_s:
                break
    return states


def _cut(states: Sequence[CarState], track: Track, rng: np.random.Generator,
         situation: str, track_name: str) -> StateWindow:
    """One window of 1-5 s in 4-13 evenly spaced samples from a run."""
    length = float(rng.choice(np.arange(WINDOW_S[0], WINDOW_S[1] + 0.25, 0.5)))
    samples = int(rng.integers(WINDOW_SAMPLES[0], WINDOW_SAMPLES[1] + 1))
    end_time = states[-1].time
    if situation == "crashed":
        latest = end_time - length
        earliest = max(latest - 1.0, 0.0)
    else:
        earliest, latest = min(WARMUP_S, end_time - length), end_time - length
    start = float(rng.uniform(earliest, max(latest, earliest)))
    dt = states[1].time - states[0].time
    picks = [min(int(round((start + i * length / (samples - 1)) / dt)), len(states) - 1)
             for i in range(samples)]
    chosen = [states[i] for i in picks]
    d_race = []
    hint: float | None = None
    for st in chosen:
        s_r, d_r = track.raceline.to_frenet(st.x, st.y, hint)
        hint = s_r
        d_race.append(d_r)
    channels = {
        "s_pos": [st.s_pos for st in chosen],
        "d_pos": [st.d_pos for st in chosen],
        "s_speed": [st.s_speed for st in chosen],
        "d_speed": [st.d_speed for st in chosen],
        "d_left": [st.d_left for st in chosen],
        "d_right": [st.d_right for st in chosen],
        "d_race": d_race,
    }
    last = chosen[-1]
    return StateWindow(
        length, channels,
        reversing=any(st.reversing for st in chosen),
        crashed=last.crashed,
        facing_wall=last.facing_wall,
        extras={"situation": situation, "track": track_name},
    )


def _quota(n: int, shares: dict[str, int]) -> dict[str, int]:
    """Split ``n`` by ``shares`` (largest remainder first, ties in declaration order)."""
    total = sum(shares.values())
    counts = {name: (n * share) // total for name, share in shares.items()}
    by_remainder = sorted(shares, key=lambda name: -((n * shares[name]) % total))
    for name in by_remainder[: n - sum(counts.values())]:
        counts[name] += 1
    return counts


def generate_windows(
    n: int = 240,
    seed: int = 0,
    tracks: Sequence[str] = tuple(BUILTIN_TRACKS),
    progress: Callable[[int], None] | None = None,
) -> list[StateWindow]:
    """``n`` windows across the situations (shares in :data:`SITUATIONS`), reproducible by seed.

    Windows that come out unusable (a crashed run that did not crash) are redrawn.
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    unknown = [t for t in tracks if t not in BUILTIN_TRACKS]
    if unknown:
        raise ValueError(f"unknown track(s) {unknown}; built-in: {', '.join(BUILTIN_TRACKS)}")
    rng = np.random.default_rng(seed)
    windows: list[StateWindow] = []
    for situation, count in _quota(n, SITUATIONS).items():
        made = 0
        attempts = 0
        while made < count:
            attempts += 1
            if attempts > 20 * count + 20:
                raise RuntimeError(f"could not generate {count} {situation!r} windows")
            track_name = str(rng.choice(list(tracks)))
            plan = _plan(situation, track_name, rng)
            states = _drive(plan, int(rng.integers(0, 2**31 - 1)))
            if situation == "crashed" and not states[-1].crashed:
                continue
            windows.append(_cut(states, _track(track_name), rng, situation, track_name))
            made += 1
            if progress is not None:
                progress(1)
    return windows


@dataclass
class DatasetSummary:
    """What ``write_dataset`` wrote."""

    directory: Path
    seed: int
    windows: int
    files: dict[str, int] = field(default_factory=dict)  # file name -> windows
    positive_rate: dict[str, float] = field(default_factory=dict)  # instruction -> share true

    def to_json(self) -> dict:
        return {
            "format": "llmxrobot",
            "seed": self.seed,
            "windows": self.windows,
            "files": self.files,
            "positive_rate": self.positive_rate,
        }


def write_dataset(
    out_dir: str | Path,
    n: int = 240,
    seed: int = 0,
    tracks: Sequence[str] = tuple(BUILTIN_TRACKS),
    progress: Callable[[int], None] | None = None,
) -> DatasetSummary:
    """Generate ``n`` windows and write one LLMxRobot file per situation plus a manifest."""
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    windows = generate_windows(n, seed, tracks, progress)
    by_situation: dict[str, list[StateWindow]] = {}
    for window in windows:
        by_situation.setdefault(str(window.extras["situation"]), []).append(window)
    summary = DatasetSummary(directory, seed, len(windows))
    for situation, items in by_situation.items():
        write_windows(directory / f"{situation}.json", items)
        summary.files[f"{situation}.json"] = len(items)
    for check in PAPER_CHECKS:
        summary.positive_rate[check.instruction] = round(
            sum(check(w) for w in windows) / len(windows), 4
        )
    (directory / MANIFEST_NAME).write_text(json.dumps(summary.to_json(), indent=2) + "\n",
                                           encoding="utf-8")
    return summary


@dataclass(frozen=True)
class DatasetFile:
    """One LLMxRobot file of a dataset directory."""

    path: Path
    windows: list[StateWindow]


def read_dataset(directory: str | Path, files: Iterable[str] | None = None) -> list[DatasetFile]:
    """Every ``*.json`` file of ``directory`` (except the manifest), sorted by name.

    A file that is not valid LLMxRobot data raises StateFormatError naming the file.
    """
    folder = Path(directory)
    if not folder.is_dir():
        raise StateFormatError(f"{folder}: not a directory of LLMxRobot files")
    paths = sorted(p for p in folder.glob("*.json") if p.name != MANIFEST_NAME)
    if files is not None:
        wanted = set(files)
        paths = [p for p in paths if p.name in wanted or p.stem in wanted]
    if not paths:
        raise StateFormatError(f"{folder}: no *.json robot-state files found")
    return [DatasetFile(p, read_windows(p)) for p in paths]
