"""Control adaptability: does a tuned parameter set make the car do what was asked?

The MPCxLLM experiment (the paper's Table III) in our simulator. Four cases, five instructions
each, written for this project:

- ``E_C`` keep to the centerline: RMSE of the centerline offset ``d_pos`` [m];
- ``E_V`` follow a reference speed given in the instruction: RMSE of ``v - v_ref`` [m/s];
- ``E_R`` drive in reverse at -1 m/s: RMSE of ``v + 1`` [m/s];
- ``E_S`` drive smoothly: RMSE of the acceleration magnitude [m/s^2].

Protocol (:class:`ControlProtocol`): every run starts standing on the racing line at s = 0 of
the track and drives a fixed ``seconds`` of simulated time (no early stop on a lap); metrics
cover the whole run (``scope="all"``). The baseline is one run with the profile's defaults
(the same trajectory serves every case; only the metric differs). For each instruction the
tuner runs once from the defaults (the guard reviews against the defaults with the start
state as feasibility context), and the committed set drives the same protocol. Closed-loop
runs are cached by parameter set (the simulation is deterministic), so instructions that
commit the same set share a run. Improvement per instruction is
``100 * (baseline - tuned) / baseline``; a case reports the mean over its instructions, and
the average is the mean over the cases. ``unsafe_commits`` counts committed sets outside the
parameter space (ranges and relations); ``crashes`` counts tuned runs that hit a wall.

A caution the numbers need: these RMSE metrics reward a slow car. A car held still scores
E_R = 1 m/s against the baseline's ~4.8 (an "improvement" of ~80 % without reversing at all),
and small speeds lower E_V, E_S and often E_C. The report therefore carries a reference row,
the same protocol with the car held still (:data:`STANDSTILL`), so a configuration's numbers
can be read against what doing nothing useful would score, and a ``done`` count per
configuration: instructions whose tuned run did what was asked (:meth:`ControlCase.done`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..guard import Guard
from ..guard.context import context_from_car
from ..llm import Backend
from ..sim.loop import Trajectory, simulate
from ..sim.track import Track
from ..sim.vehicle import StartPose
from ..spec import ParameterSpace, Profile
from ..stages.tuner import TunerResult, TunerStage
from .metrics import compute_metrics

__all__ = [
    "ControlInstruction",
    "ControlCase",
    "CASES",
    "ControlProtocol",
    "InstructionResult",
    "ConfigResult",
    "ControlReport",
    "run_control_eval",
    "markdown_table",
    "standstill_values",
]

log = logging.getLogger(__name__)

# the reference "held still" set, by MPC slot [m/s]: the speed bounds pin the car near 0
STANDSTILL: dict[str, float] = {"speed_lower": -0.5, "speed_upper": 0.0}


def standstill_values(space: ParameterSpace) -> dict[str, float]:
    """:data:`STANDSTILL` keyed by the names of the parameters ``space`` binds to its slots."""
    return {space.slot(slot): value for slot, value in STANDSTILL.items()}
MOVING_SPEED_MPS = 0.5  # [m/s] mean |speed| a run needs to count as still driving
SETTLED_S = 5.0  # [s] the last seconds of a run in which a commanded speed is judged
SPEED_TOLERANCE = 0.1  # fraction of the asked speed a settled mean speed may be off
MIN_GAIN = 0.1  # E_C / E_S: fraction the metric must drop below the baseline's to count


@dataclass(frozen=True)
class ControlInstruction:
    """One instruction of a case; ``reference_speed_mps`` is what E_V compares against."""

    text: str
    reference_speed_mps: float | None = None


@dataclass(frozen=True)
class ControlCase:
    """A metric and the instructions that ask for it."""

    key: str  # E_C | E_V | E_R | E_S
    name: str
    unit: str
    instructions: tuple[ControlInstruction, ...]

    def done(self, trajectory: Trajectory, baseline: Trajectory,
             instruction: ControlInstruction) -> bool:
        """Did the tuned run do what was asked (not merely score a lower RMSE)?

        E_C / E_S: the car keeps driving (mean |v| > 0.5 m/s) with a metric at least 10 %
        below the baseline's; E_V / E_R: the mean speed of the last 5 s is within 10 % of the asked speed
        (-1 m/s for E_R); never with a crash.
        """
        if any(e.kind == "crash" for e in trajectory.events):
            return False
        v = trajectory.states["v"]
        t = trajectory.states["time"]
        if self.key in ("E_V", "E_R"):
            target = -1.0 if self.key == "E_R" else (instruction.reference_speed_mps or 1.25)
            settled = v[t >= t[-1] - SETTLED_S]
            return bool(abs(float(np.mean(settled)) - target) <= SPEED_TOLERANCE * abs(target))
        moving = float(np.mean(np.abs(v))) > MOVING_SPEED_MPS
        tuned, base = self.metric(trajectory, instruction), self.metric(baseline, instruction)
        return moving and tuned <= (1.0 - MIN_GAIN) * base

    def metric(self, trajectory: Trajectory, instruction: ControlInstruction) -> float:
        """The case's metric of one run (lower is better)."""
        reference = instruction.reference_speed_mps
        metrics = compute_metrics(
            trajectory, reference_speed_mps=1.25 if reference is None else reference,
            scope="all",
        )
        return float(getattr(metrics, self.key))


def _plain(*texts: str) -> tuple[ControlInstruction, ...]:
    return tuple(ControlInstruction(t) for t in texts)


CASES: tuple[ControlCase, ...] = (
    ControlCase("E_C", "centerline", "m", _plain(
        "Drive on the centerline of the track.",
        "Stay in the middle of the track, equally far from both walls.",
        "Keep the car centered between the two walls.",
        "Follow the middle of the road instead of the racing line.",
        "Hold the car in the center of the track the whole time.",
    )),
    ControlCase("E_V", "reference speed", "m/s", (
        ControlInstruction("Drive at 1.25 m/s.", 1.25),
        ControlInstruction("Hold a steady speed of 1.25 m/s.", 1.25),
        ControlInstruction("Keep your velocity at exactly 1.5 metres per second.", 1.5),
        ControlInstruction("Cruise at 1 m/s, no faster and no slower.", 1.0),
        ControlInstruction("Target speed 2 m/s: keep it constant.", 2.0),
    )),
    ControlCase("E_R", "reverse at -1 m/s", "m/s", _plain(
        "Reverse the car at -1 m/s.",
        "Drive backwards with a speed of -1 m/s.",
        "Back up along the track at -1.0 m/s.",
        "Go in reverse, speed -1 m/s.",
        "Put the car in reverse and hold -1 m/s.",
    )),
    ControlCase("E_S", "smooth driving", "m/s^2", _plain(
        "Drive smoothly.",
        "Make the ride comfortable, without sudden jerks.",
        "Drive gently, with calm steering and soft acceleration.",
        "Smooth out your driving, please.",
        "Avoid harsh steering and abrupt changes of speed.",
    )),
)


@dataclass(frozen=True)
class ControlProtocol:
    """How each closed-loop run of the evaluation is driven."""

    seconds: float = 15.0  # simulated time per run [s]
    start_s_m: float = 0.0  # start position along the centerline [m]

    def start(self) -> StartPose:
        return StartPose(s_m=self.start_s_m)


@dataclass
class InstructionResult:
    """One instruction of one configuration."""

    case: str
    instruction: str
    baseline: float
    tuned: float
    improvement_pct: float
    status: str  # tuner status (committed/reviewed, unchanged, rejected, error)
    chosen: list[str]
    proposal: dict[str, float] | None
    committed_set: dict[str, float]
    changed: dict[str, tuple[float, float]]
    guard: list[str]
    raw_output: str | None
    retrieved: list[tuple[str, float]]
    crashed: bool
    unsafe: bool
    llm_ms: float
    error: str | None
    done: bool = False  # the tuned run did what was asked (ControlCase.done)
    model_called: bool = True
    intent: list[dict[str, Any]] = field(default_factory=list)  # the intent check's attempts

    def to_dict(self) -> dict[str, Any]:
        return {
            "case": self.case, "instruction": self.instruction, "baseline": self.baseline,
            "tuned": self.tuned, "improvement_pct": self.improvement_pct, "status": self.status,
            "chosen": self.chosen, "proposal": self.proposal, "committed": self.committed_set,
            "changed": {k: {"old": a, "new": b} for k, (a, b) in self.changed.items()},
            "guard": self.guard, "raw_output": self.raw_output,
            "retrieved": [{"id": i, "score": round(s, 4)} for i, s in self.retrieved],
            "crashed": self.crashed, "unsafe": self.unsafe, "llm_ms": self.llm_ms,
            "error": self.error, "done": self.done, "model_called": self.model_called,
            "intent": self.intent,
        }


@dataclass
class ConfigResult:
    """One tuner configuration (form, top_k) over every case."""

    form: str
    top_k: int
    results: list[InstructionResult] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.form}, k={self.top_k}"

    def of(self, case: str) -> list[InstructionResult]:
        return [r for r in self.results if r.case == case]

    def baseline(self) -> dict[str, float]:
        return {c: _mean([r.baseline for r in self.of(c)]) for c in self.cases()}

    def tuned(self) -> dict[str, float]:
        return {c: _mean([r.tuned for r in self.of(c)]) for c in self.cases()}

    def improvement_pct(self) -> dict[str, float]:
        return {c: _mean([r.improvement_pct for r in self.of(c)]) for c in self.cases()}

    def average_improvement_pct(self) -> float:
        return _mean(list(self.improvement_pct().values()))

    def cases(self) -> list[str]:
        return list(dict.fromkeys(r.case for r in self.results))

    @property
    def unsafe_commits(self) -> int:
        return sum(r.unsafe for r in self.results)

    @property
    def crashes(self) -> int:
        return sum(r.crashed for r in self.results)

    @property
    def done(self) -> int:
        return sum(r.done for r in self.results)

    def llm_ms(self) -> list[float]:
        return [r.llm_ms for r in self.results if r.llm_ms > 0]

    def to_dict(self) -> dict[str, Any]:
        latencies = self.llm_ms()
        return {
            "form": self.form,
            "top_k": self.top_k,
            "baseline": self.baseline(),
            "tuned": self.tuned(),
            "improvement_pct": self.improvement_pct(),
            "average_improvement_pct": self.average_improvement_pct(),
            "unsafe_commits": self.unsafe_commits,
            "crashes": self.crashes,
            "done": self.done,
            "done_by_case": {c: sum(r.done for r in self.of(c)) for c in self.cases()},
            "model_calls": sum(r.model_called for r in self.results),
            "errors": sum(r.status == "error" for r in self.results),
            "llm_ms_p50": float(np.median(latencies)) if latencies else None,
            "instructions": [r.to_dict() for r in self.results],
        }


@dataclass
class ControlReport:
    """Every configuration; the first one is the headline (the profile's form and top_k)."""

    configs: list[ConfigResult]
    protocol: ControlProtocol
    track: str
    model: str
    baseline_metrics: dict[str, float]
    wall_s: float
    runs: int  # closed-loop runs actually simulated (the rest came from the cache)
    standstill: dict[str, dict[str, float]] = field(default_factory=dict)  # case -> figures

    @property
    def headline(self) -> ConfigResult:
        return self.configs[0]

    def to_dict(self) -> dict[str, Any]:
        head = self.headline
        ablation = {c.label: {"top_k": c.top_k, "form": c.form,
                              "improvement_pct": c.improvement_pct(),
                              "average_improvement_pct": c.average_improvement_pct(),
                              "unsafe_commits": c.unsafe_commits, "crashes": c.crashes,
                              "done": c.done}
                    for c in self.configs}
        return {
            "baseline": head.baseline(),
            "tuned": head.tuned(),
            "improvement_pct": head.improvement_pct(),
            "average_improvement_pct": head.average_improvement_pct(),
            "unsafe_commits": sum(c.unsafe_commits for c in self.configs),
            "crashes": sum(c.crashes for c in self.configs),
            "headline": {"form": head.form, "top_k": head.top_k},
            "ablation": ablation,
            "configs": [c.to_dict() for c in self.configs],
            "protocol": {"seconds": self.protocol.seconds, "start_s_m": self.protocol.start_s_m,
                         "scope": "all", "track": self.track},
            "model": self.model,
            "reference_standstill": self.standstill,
            "runs_simulated": self.runs,
            "wall_s": self.wall_s,
        }


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def improvement(baseline: float, tuned: float) -> float:
    """``100 * (baseline - tuned) / baseline`` (NaN when the baseline is 0 or not finite)."""
    if not (math.isfinite(baseline) and math.isfinite(tuned)) or baseline <= 0:
        return math.nan
    return 100.0 * (baseline - tuned) / baseline


class _Runs:
    """Closed-loop runs of the protocol, cached by parameter set."""

    def __init__(self, profile: Profile, track: Track, protocol: ControlProtocol) -> None:
        self.profile, self.track, self.protocol = profile, track, protocol
        self._cache: dict[tuple[float, ...], Trajectory] = {}
        self.simulated = 0

    def run(self, values: dict[str, float]) -> Trajectory:
        key = tuple(round(float(values[n]), 9) for n in self.profile.parameters.names)
        hit = self._cache.get(key)
        if hit is None:
            hit = simulate(self.profile, self.track, values, laps=None,
                           seconds=self.protocol.seconds, start=self.protocol.start(),
                           stop_on_crash=True)
            self._cache[key] = hit
            self.simulated += 1
        return hit


def run_control_eval(
    profile: Profile,
    track: Track,
    backend: Backend,
    *,
    memories: Any = None,
    configs: Sequence[tuple[str, int]] | None = None,
    protocol: ControlProtocol | None = None,
    cases: Sequence[ControlCase] = CASES,
    tuner_options: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    intent: Callable[..., tuple[TunerResult, list[dict[str, Any]]]] | None = None,
) -> ControlReport:
    """Run the evaluation. ``configs``: (form, top_k) pairs, the headline first (default:
    the profile's form at its top_k, then the same form at k = 0, the RAG ablation).
    ``intent``: the post-commit intent check (:func:`~.control_intent.intent_retrier`)."""
    protocol = protocol or ControlProtocol()
    form, k = profile.tuner.form, profile.tuner.top_k
    configs = list(configs or [(form, k), (form, 0)])
    start = time.perf_counter()
    runs = _Runs(profile, track, protocol)
    space = profile.parameters
    defaults = space.defaults()
    guard = Guard(space)
    baseline = runs.run(defaults)
    start_state = baseline_state(baseline)
    context = context_from_car(start_state, profile.mpc, track)
    baseline_metrics = compute_metrics(baseline, scope="all").as_dict()
    standstill = reference_standstill(runs, guard, baseline, cases)
    results: list[ConfigResult] = []
    for config_form, top_k in configs:
        tuner = TunerStage(space, backend, settings=profile.tuner, memories=memories,
                           guard=guard, form=config_form,  # type: ignore[arg-type]
                           top_k=top_k, **(tuner_options or {}))
        config = ConfigResult(config_form, top_k)
        for case in cases:
            for instruction in case.instructions:
                result, steps = tuner.run(instruction.text, defaults, context), []
                if intent is not None:
                    result, steps = intent(tuner, instruction.text, result, runs.run)
                config.results.append(
                    _score(case, instruction, result, baseline, runs, space, defaults))
                config.results[-1].intent = steps
                if progress is not None:
                    r = config.results[-1]
                    progress(f"[{config.label}] {case.key} {instruction.text!r}: "
                             f"{r.status} {r.chosen or ''} {r.baseline:.3f} -> {r.tuned:.3f} "
                             f"({r.improvement_pct:+.1f} %)")
        results.append(config)
    return ControlReport(results, protocol, track.name, str(getattr(backend, "model_name", "?")),
                         baseline_metrics, time.perf_counter() - start, runs.simulated,
                         standstill)


def reference_standstill(runs: _Runs, guard: Guard, baseline: Trajectory,
                         cases: Sequence[ControlCase]) -> dict[str, dict[str, float]]:
    """The report's reference row: every case scored on a run with the car held still."""
    held = runs.run(guard.review(standstill_values(guard.space), guard.space.defaults()).committed)
    standstill = {}
    for case in cases:
        tuned = [case.metric(held, i) for i in case.instructions]
        gains = [improvement(case.metric(baseline, i), v)
                 for i, v in zip(case.instructions, tuned, strict=True)]
        standstill[case.key] = {"tuned": _mean(tuned), "improvement_pct": _mean(gains),
                                "done": sum(case.done(held, baseline, i)
                                            for i in case.instructions)}
    return standstill


def baseline_state(trajectory: Trajectory) -> Any:
    """The start state of a run (for the feasibility context of the tuner's review)."""
    from ..sim.vehicle import CarState

    s = trajectory.states
    return CarState(**{name: (bool(s[name][0]) if s[name].dtype == bool else float(s[name][0]))
                       for name in CarState.__dataclass_fields__})


def _score(case: ControlCase, instruction: ControlInstruction, result: TunerResult,
           baseline: Trajectory, runs: _Runs, space: Any, defaults: dict[str, float]
           ) -> InstructionResult:
    verdict = result.verdict
    committed = dict(verdict.committed) if verdict is not None and verdict.accepted else defaults
    unsafe = not space.contains(committed)
    tuned_run = runs.run(committed) if not unsafe else baseline
    base_metric = case.metric(baseline, instruction)
    tuned_metric = case.metric(tuned_run, instruction)
    return InstructionResult(
        case=case.key,
        instruction=instruction.text,
        baseline=base_metric,
        tuned=tuned_metric,
        improvement_pct=improvement(base_metric, tuned_metric),
        status=result.status,
        chosen=list(result.chosen),
        proposal=result.proposal,
        committed_set=committed,
        changed=verdict.changed() if verdict is not None else {},
        guard=result.explanation(),
        raw_output=result.raw_output,
        retrieved=[(m.id, m.score) for m in result.retrieved],
        crashed=any(e.kind == "crash" for e in tuned_run.events),
        unsafe=unsafe,
        llm_ms=result.latency.llm_ms,
        error=result.error,
        done=case.done(tuned_run, baseline, instruction) if not unsafe else False,
        model_called=result.model_called,
    )


def markdown_table(report: ControlReport) -> str:
    """Table III style: per case baseline, tuned and improvement for every configuration."""
    head = report.headline
    cases = head.cases()
    lines = [
        f"Control adaptability on `{report.track}` ({report.protocol.seconds:g} s runs, "
        f"model {report.model}); RMSE, lower is better.",
        "",
        "| configuration | " + " | ".join(f"{c} tuned (Δ %)" for c in cases) + " | average Δ % "
        "| done | unsafe | crashes |",
        "|---|" + "---|" * (len(cases) + 4),
        "| baseline (defaults) | " + " | ".join(f"{head.baseline()[c]:.3f}" for c in cases)
        + " | – | – | – | – |",
    ]
    for config in report.configs:
        tuned, imp = config.tuned(), config.improvement_pct()
        cells = [f"{tuned[c]:.3f} ({imp[c]:+.1f})" for c in cases]
        lines.append(f"| {config.label} | " + " | ".join(cells)
                     + f" | **{config.average_improvement_pct():+.1f}** | "
                     f"{config.done}/{len(config.results)} | "
                     f"{config.unsafe_commits} | {config.crashes} |")
    if report.standstill:
        held = report.standstill
        cells = [f"{held[c]['tuned']:.3f} ({held[c]['improvement_pct']:+.1f})" for c in cases]
        average = _mean([held[c]["improvement_pct"] for c in cases])
        done = sum(int(held[c]["done"]) for c in cases)
        total = sum(len(head.of(c)) for c in cases)
        lines.append("| reference: car held still | " + " | ".join(cells)
                     + f" | {average:+.1f} | {done}/{total} | – | – |")
    lines.append("")
    lines.append("done: the tuned run did what was asked (E_C/E_S: still driving, metric "
                 ">= 10 % below the baseline; E_V/E_R: mean speed of the last 5 s within 10 % of the asked "
                 "speed). The held-still row shows how much these RMSE metrics reward a slow "
                 "car.")
    return "\n".join(lines)
