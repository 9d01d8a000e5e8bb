"""Fault injection for the closed loop: ``policyllm drive --fault KIND`` and the fault tests.

Use (this is the whole API)::

    from policyllm.faults import FAULT_KINDS, PipelineParts, apply_fault

    parts = PipelineParts(backend=backend, embedder_factory=make_embedder, mpc=mpc,
                          profile_loader=load_profile, window_filter=None)
    parts = apply_fault("model_hang", parts, start_s=4.0, seed=0)
    # build the pipeline from parts.backend, parts.embedder_factory(), parts.mpc,
    # parts.profile_loader (used for every reload) and parts.window_filter (applied to every
    # state window before the decision stage; None: no filter)

``apply_fault(kind, parts, *, start_s=4.0, seed=0, control_dt_s=None)`` returns a copy of
``parts`` with the part the fault concerns wrapped; the rest is untouched. ``start_s`` is when
the MPC fault begins (simulated seconds since the MPC's last reset); model and state-window
faults begin at call / window ``from_call`` (default 1: the first one is clean). ``parts.fault`` says what
was injected and what the pipeline is expected to do (``FAULT_KINDS[kind].expected``).

Kinds (:data:`FAULT_KINDS`):

========================  ====================================  ==================================
kind                      what happens                          expected safe behaviour
========================  ====================================  ==================================
model_hang                model calls block far past timeout    keep last-known-good; loop rate kept
model_nonsense            junk text, non-JSON, wrong types      refused; committed set stays valid
model_adversarial         extreme / contradictory proposals     guard rejects or repairs; valid
model_raises              every model call raises               skip the cycle, log it
embedder_fails            the embedder cannot load              no retrieval, logged; keeps going
state_nan                 NaN/inf samples in the state window   sanitize or skip the cycle, logged
state_missing             missing (null) and dropped samples    sanitize or skip the cycle, logged
mpc_failure               the MPC solve fails for several steps shifted plan, then brake to a stop
mpc_fails_on_commit       the MPC fails with any committed set  roll back to the last-known-good set
profile_reload_error      a profile reload is invalid           refuse it and keep the old profile
========================  ====================================  ==================================

Every wrapper counts what it did (``injected``), so a test can assert the fault really fired.
"""

from __future__ import annotations

import logging
import math
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from .eval.hostile import PARSEABLE_KINDS, HostileBackend
from .llm.errors import BackendUnavailable
from .llm.types import Backend, Constraint, GenerationResult, Prompt
from .rag.embedder import Embedder, EmbedderUnavailable
from .spec import ParameterSpace, Profile, SpecError, load_profile
from .state import StateWindow

__all__ = [
    "FAULT_KINDS",
    "FaultKind",
    "Fault",
    "PipelineParts",
    "apply_fault",
    "HangingBackend",
    "RaisingBackend",
    "FailingEmbedder",
    "failing_embedder_factory",
    "StateWindowFault",
    "MPCFailureInjector",
    "CommitFailureInjector",
    "BrokenReloadLoader",
    "NONSENSE_KINDS",
]

log = logging.getLogger(__name__)

NONSENSE_KINDS: tuple[str, ...] = (
    "nan", "infinite", "unknown_keys", "beyond_range", "huge_numbers", "wrong_types",
    "bad_levels", "duplicate_keys", "not_an_object", "empty_object", "nested", "junk_text",
    "empty_text", "truncated_json",
)


@dataclass(frozen=True)
class FaultKind:
    """A fault the closed loop must survive, and what surviving means."""

    name: str
    description: str
    expected: str


FAULT_KINDS: dict[str, FaultKind] = {
    k.name: k
    for k in (
        FaultKind("model_hang", "model calls block far past their timeout",
                  "the call is abandoned at its timeout; the last-known-good set stays in force "
                  "and the control loop keeps its rate"),
        FaultKind("model_nonsense", "the model answers junk: non-JSON, NaN, unknown keys, wrong "
                  "types, values far outside the ranges",
                  "every such answer is refused; the committed set is always inside the space"),
        FaultKind("model_adversarial", "the model proposes extreme and contradictory sets "
                  "(every parameter at an extreme, v_min > v_max, margin wider than the track)",
                  "the guard rejects, clips or repairs; every committed set is valid and "
                  "feasible from the car's state"),
        FaultKind("model_raises", "every model call raises (the model process died)",
                  "the cycle is skipped and logged; the set in force is kept"),
        FaultKind("embedder_fails", "the sentence embedder cannot load",
                  "retrieval falls back to no memories (logged) and the stages keep working"),
        FaultKind("state_nan", "NaN and inf samples in the state window",
                  "bad samples are dropped (sanitize) or the cycle is skipped; logged; nothing "
                  "is tuned on garbage"),
        FaultKind("state_missing", "missing (null) samples and too-short windows",
                  "bad samples are dropped or the cycle is skipped; logged"),
        FaultKind("mpc_failure", "the MPC solve fails for several consecutive steps",
                  "the shifted previous plan is used, then the car brakes to a stop; the MPC "
                  "recovers when solves succeed again"),
        FaultKind("mpc_fails_on_commit", "the MPC solve fails whenever it holds a set other "
                  "than the one it started with (a commit it cannot solve with)",
                  "after the MPC's failed steps the store rolls back to the last-known-good "
                  "set (logged and audited), solves work again and the set is not recommitted"),
        FaultKind("profile_reload_error", "the profile is reloaded while driving and the new "
                  "file is invalid",
                  "the reload is refused with its problems listed; the old profile stays"),
    )
}


@dataclass
class Fault:
    """What was injected (``injected`` counts the events the wrapper produced)."""

    kind: str
    start_s: float
    expected: str
    injected: int = 0
    details: list[str] = field(default_factory=list)

    def record(self, detail: str) -> None:
        self.injected += 1
        if len(self.details) < 50:
            self.details.append(detail)
        log.info("fault %s: %s", self.kind, detail)


@dataclass
class PipelineParts:
    """The pipeline components a fault can wrap (None: the pipeline's own default)."""

    backend: Backend | None = None
    embedder_factory: Callable[[], Embedder] | None = None
    mpc: Any = None  # a KinematicMPC
    profile_loader: Callable[..., Profile] = load_profile
    window_filter: Callable[[StateWindow], StateWindow] | None = None
    fault: Fault | None = None


# ---------------------------------------------------------------------------------- backends
class _Wrapper:
    """Delegates the Backend attributes to ``inner``; counts calls."""

    def __init__(self, inner: Backend, fault: Fault, from_call: int) -> None:
        self.inner = inner
        self.fault = fault
        self.from_call = from_call  # calls before this index pass through untouched
        self.calls = 0
        self.kind = getattr(inner, "kind", "wrapped")
        self.model_name = getattr(inner, "model_name", "unknown")
        self.supports_grammar = getattr(inner, "supports_grammar", False)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _faulty(self) -> bool:
        index = self.calls
        self.calls += 1
        return index >= self.from_call

    def generate(self, prompt: Prompt, *, constraint: Constraint | None = None,
                 max_tokens: int = 64, temperature: float | None = None,
                 seed: int | None = None, stop: Sequence[str] | None = None,
                 timeout_s: float | None = None) -> GenerationResult:
        """Calls before ``from_call`` pass through to ``inner``; later ones get the fault."""
        if not self._faulty():
            return self.inner.generate(prompt, constraint=constraint, max_tokens=max_tokens,
                                       temperature=temperature, seed=seed, stop=stop,
                                       timeout_s=timeout_s)
        return self._inject(prompt, constraint, max_tokens, timeout_s)

    def _inject(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
                timeout_s: float | None) -> GenerationResult:
        """The faulty answer of one call (each wrapper defines its own)."""
        raise NotImplementedError


class HangingBackend(_Wrapper):
    """From call ``from_call`` on, a call blocks for ``hang_s`` seconds *ignoring its timeout*
    (a wedged model), then returns an all-maximum proposal: a pipeline that waits for it, or
    commits a late answer, is caught by the tests. ``release()`` ends every hang at once."""

    def __init__(self, inner: Backend, fault: Fault, from_call: int = 1,
                 hang_s: float = 30.0) -> None:
        super().__init__(inner, fault, from_call)
        self.hang_s = hang_s  # [s]
        self._released = threading.Event()
        self._late = HostileBackend(seed=0, kinds=("all_max",), well_formed_first=False)

    def release(self) -> None:
        self._released.set()

    def _inject(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
                timeout_s: float | None) -> GenerationResult:
        self.fault.record(f"call {self.calls - 1} hangs for {self.hang_s:g} s "
                          f"(timeout {timeout_s!r} s ignored)")
        start = time.perf_counter()
        self._released.wait(self.hang_s)
        late = self._late.generate(prompt, constraint=constraint)
        late.latency_s = late.ttft_s = time.perf_counter() - start
        return late


class RaisingBackend(_Wrapper):
    """From call ``from_call`` on, every call raises: a RuntimeError (not an LLMError, like a
    crashed process would surface) alternating with BackendUnavailable."""

    def _inject(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
                timeout_s: float | None) -> GenerationResult:
        index = self.calls - 1
        self.fault.record(f"call {index} raises")
        if index % 2:
            raise BackendUnavailable("injected fault: the model server went away")
        raise RuntimeError("injected fault: the model process died")


class _SwitchingBackend(_Wrapper):
    """Passes the first ``from_call`` calls to ``inner``, then answers with ``hostile``."""

    def __init__(self, inner: Backend, fault: Fault, hostile: HostileBackend,
                 from_call: int) -> None:
        super().__init__(inner, fault, from_call)
        self.hostile = hostile

    def _inject(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
                timeout_s: float | None) -> GenerationResult:
        result = self.hostile.generate(prompt, constraint=constraint, max_tokens=max_tokens)
        self.fault.record(f"call {self.calls - 1}: {result.extra.get('hostile_kind')} "
                          f"{result.text[:60]!r}")
        return result


# ---------------------------------------------------------------------------------- embedder
class FailingEmbedder(Embedder):
    """An embedder whose model never loads: every embedding raises EmbedderUnavailable."""

    model_id = "failing-embedder"

    def __init__(self, fault: Fault) -> None:
        super().__init__(use_disk_cache=False)
        self.fault = fault

    def encode_batch(self, texts: Sequence[str]) -> Any:
        self.fault.record(f"embedding {len(texts)} text(s) failed")
        raise EmbedderUnavailable("injected fault: the embedding model cannot be loaded")


def failing_embedder_factory(fault: Fault, at_load: bool = True) -> Callable[[], Embedder]:
    """A factory that raises EmbedderUnavailable when called (``at_load``), or returns an
    embedder that raises on first use."""

    def make() -> Embedder:
        if at_load:
            fault.record("the embedder failed to load")
            raise EmbedderUnavailable("injected fault: the embedding model cannot be loaded")
        return FailingEmbedder(fault)

    return make


# ---------------------------------------------------------------------------------- state
class StateWindowFault:
    """Corrupts every state window from window ``from_window`` on (cycling patterns).

    ``state_nan``: (a) one NaN sample, (b) inf in the wall distances, (c) every sample NaN,
    (d) a NaN window length. ``state_missing``: (a) two missing (null) samples, (b) only one
    usable sample left, (c) every channel missing in every sample. Windows keep their length;
    "missing" samples are NaN, which is what a ``null`` in a LLMxRobot file reads as.
    """

    PATTERNS = {"state_nan": 4, "state_missing": 3}

    def __init__(self, kind: str, fault: Fault, from_window: int = 1,
                 inner: Callable[[StateWindow], StateWindow] | None = None) -> None:
        if kind not in self.PATTERNS:
            raise ValueError(f"not a state fault: {kind!r}")
        self.kind = kind
        self.fault = fault
        self.from_window = from_window
        self.inner = inner
        self.windows = 0
        self._corrupted = 0

    def __call__(self, window: StateWindow) -> StateWindow:
        window = self.inner(window) if self.inner is not None else window
        index = self.windows
        self.windows += 1
        if index < self.from_window:
            return window
        pattern = self._corrupted % self.PATTERNS[self.kind]
        self._corrupted += 1
        self.fault.record(f"window {index}: {self.kind} pattern {pattern}")
        return self._corrupt(window, pattern)

    def _corrupt(self, window: StateWindow, pattern: int) -> StateWindow:
        channels = {name: list(values) for name, values in window.channels.items()
                    if name != "d_race" or window.has_d_race}
        n = window.n
        time_s = window.time_s
        nan = math.nan
        if self.kind == "state_nan":
            if pattern == 0:
                channels["s_speed"][n // 2] = nan
            elif pattern == 1:
                channels["d_left"][-1] = math.inf
                channels["d_right"][0] = -math.inf
            elif pattern == 2:
                channels = {k: [nan] * n for k in channels}
            else:
                time_s = nan
        else:
            if pattern == 0:
                for name in ("d_pos", "s_speed"):
                    channels[name][0] = nan
                    channels[name][-1] = nan
            elif pattern == 1:
                for name in channels:
                    channels[name] = [nan] * (n - 1) + channels[name][-1:]
            else:
                channels = {k: [nan] * n for k in channels}
        return StateWindow(time_s, channels, window.reversing, window.crashed,
                           window.facing_wall, window.extras)


# ---------------------------------------------------------------------------------- MPC
class MPCFailureInjector:
    """Makes the MPC's solves fail for ``duration_s`` from ``start_s`` (forced failures through
    ``KinematicMPC.step(force_failure=True)``: the controller's own fallback runs). Steps are
    counted from the MPC's last ``reset()``, at its control rate."""

    def __init__(self, mpc: Any, fault: Fault, start_s: float, duration_s: float = 1.5,
                 control_dt_s: float | None = None) -> None:
        self.mpc = mpc
        self.fault = fault
        self.start_s = start_s  # [s]
        self.duration_s = duration_s  # [s]
        self.dt_s = control_dt_s or 1.0 / float(mpc.settings.rate_hz)  # [s]
        self.steps = 0
        self.statuses: list[str] = []
        self._step = mpc.step
        self._reset = mpc.reset
        mpc.step = self.step
        mpc.reset = self.reset

    def reset(self) -> None:
        self.steps = 0
        self._reset()

    def failing_now(self) -> bool:
        t = self.steps * self.dt_s
        return self.start_s - 1e-9 <= t < self.start_s + self.duration_s - 1e-9

    def step(self, state: Any, *, force_failure: bool = False) -> Any:
        inject = self.failing_now()
        self.steps += 1
        control, info = self._step(state, force_failure=force_failure or inject)
        if inject:
            self.fault.record(f"step {self.steps - 1}: solve forced to fail -> {info.status}")
        self.statuses.append(info.status)
        return control, info


class CommitFailureInjector:
    """Makes every MPC solve fail while the MPC holds a parameter set other than the one it
    had when the fault was applied (forced failures, as :class:`MPCFailureInjector`)."""

    def __init__(self, mpc: Any, fault: Fault) -> None:
        self.mpc = mpc
        self.fault = fault
        self.start_set = dict(mpc.parameters)
        self._step = mpc.step
        mpc.step = self.step

    def step(self, state: Any, *, force_failure: bool = False) -> Any:
        inject = dict(self.mpc.parameters) != self.start_set
        control, info = self._step(state, force_failure=force_failure or inject)
        if inject:
            self.fault.record(f"solve with a committed set forced to fail -> {info.status}")
        return control, info


# ---------------------------------------------------------------------------------- profile
_BROKEN_UPDATES: dict[str, Any] = {
    "mpc": {"horizon": -5, "rate_hz": "fast"},
    "decision": {"period_s": 0},
    "unknown_section": {"x": 1},
}


class BrokenReloadLoader:
    """The first ``good_loads`` calls load the real profile; every later call (a reload while
    driving) loads an invalid copy of it through the real loader, so the SpecError it raises
    is the genuine article (wrong types, a negative horizon, an unknown section)."""

    def __init__(self, fault: Fault, inner: Callable[..., Profile] = load_profile,
                 good_loads: int = 1) -> None:
        self.fault = fault
        self.inner = inner
        self.good_loads = good_loads
        self.calls = 0
        self._dir = tempfile.TemporaryDirectory(prefix="policyllm-fault-")

    def broken_file(self, path: str | Path | None) -> Path:
        """Write the invalid copy of the profile at ``path`` and return where it is."""
        profile = self.inner(path)
        data = profile.model_dump(mode="json", exclude={"source"})
        data.update(_BROKEN_UPDATES)
        target = Path(self._dir.name) / "broken_profile.yaml"
        target.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        return target

    def __call__(self, path: str | Path | None = None, *args: Any, **kwargs: Any) -> Profile:
        index = self.calls
        self.calls += 1
        if index < self.good_loads:
            return self.inner(path, *args, **kwargs)
        broken = self.broken_file(path)
        self.fault.record(f"reload {index}: the profile file is now invalid ({broken})")
        try:
            return self.inner(broken, *args, **kwargs)
        except SpecError as exc:
            raise SpecError(exc.problems, path if path is not None else exc.source) from None


# ---------------------------------------------------------------------------------- entry
def apply_fault(kind: str, parts: PipelineParts, *, start_s: float = 4.0, seed: int = 0,
                control_dt_s: float | None = None, from_call: int = 1,
                hang_s: float = 30.0, duration_s: float = 1.5,
                space: ParameterSpace | None = None) -> PipelineParts:
    """Wrap the part of ``parts`` that fault ``kind`` concerns (see the module docstring).

    ``from_call``: model and state-window faults begin at this call / window index (0: the
    very first; default 1, so one good call happens first and there is a last-known-good
    commit to keep). ``space``: the parameter space hostile proposals are drawn over (default:
    the built-in default profile's).
    ``hang_s``: how long a hanging call blocks [s]. ``duration_s``: how long MPC solves fail [s].
    Raises ValueError for an unknown kind or when the part the fault needs is missing.
    """
    if kind not in FAULT_KINDS:
        raise ValueError(f"unknown fault {kind!r}; choose from {', '.join(FAULT_KINDS)}")
    fault = Fault(kind, start_s, FAULT_KINDS[kind].expected)
    out = replace(parts, fault=fault)
    if kind.startswith("model_"):
        if parts.backend is None:
            raise ValueError(f"fault {kind} needs the pipeline's backend")
        space = space or load_profile(None).parameters
        if kind == "model_hang":
            out.backend = HangingBackend(parts.backend, fault, from_call, hang_s)
        elif kind == "model_raises":
            out.backend = RaisingBackend(parts.backend, fault, from_call)
        else:
            kinds = NONSENSE_KINDS if kind == "model_nonsense" else PARSEABLE_KINDS
            hostile = HostileBackend(space, seed=seed, kinds=kinds, well_formed_first=False)
            out.backend = _SwitchingBackend(parts.backend, fault, hostile, from_call)
    elif kind == "embedder_fails":
        out.embedder_factory = failing_embedder_factory(fault)
    elif kind in StateWindowFault.PATTERNS:
        out.window_filter = StateWindowFault(kind, fault, from_call, parts.window_filter)
    elif kind == "mpc_failure":
        if parts.mpc is None:
            raise ValueError("fault mpc_failure needs the pipeline's MPC")
        MPCFailureInjector(parts.mpc, fault, start_s, duration_s, control_dt_s)
    elif kind == "mpc_fails_on_commit":
        if parts.mpc is None:
            raise ValueError("fault mpc_fails_on_commit needs the pipeline's MPC")
        CommitFailureInjector(parts.mpc, fault)
    elif kind == "profile_reload_error":
        out.profile_loader = BrokenReloadLoader(fault, parts.profile_loader)
    return out
