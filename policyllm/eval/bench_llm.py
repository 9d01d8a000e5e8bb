"""``policyllm bench llm``: decode speed with and without constraints, latency, token counts,
for each constraint engine side by side (llama.cpp's grammars, outlines).

The same prompts run once under the decision grammar and once free (same ``max_tokens``), so
the two tokens/s figures differ only by the constraint. Latency mean/std over the constrained
decision calls follows the paper's Table III method. Each engine first runs the first-use
self-check (decision and tuner constraints); its outcome is part of the report, and only an
engine that passed it and parses every answer can be called the faster correct one.
"""

from __future__ import annotations

import os
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

from pydantic import BaseModel

from ..llm import (
    Backend,
    Constraint,
    Decision,
    GenerationResult,
    GrammarConstraint,
    LLMError,
    OutputParseError,
    decision_constraint,
    make_backend,
    parse_output,
    proposal_constraint,
    proposal_model,
    self_check,
)
from ..prompts.samples import BENCH_HINTS, DECISION_INSTRUCTIONS, decision_prompts, tuner_prompts
from ..spec import BackendSettings, ParameterSpace

__all__ = ["bench_llm", "bench_engine", "peak_rss_mb", "summarise", "ENGINES"]

ENGINES = ("llamacpp", "outlines")
"""Constraint engines of the llama.cpp backend kind, compared side by side."""


def peak_rss_mb() -> float:
    """Peak resident memory of this process [MiB]."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def summarise(values: Sequence[float]) -> dict[str, float]:
    """mean, std, p50, p90, p95, min, max of a sample."""
    vals = sorted(values)
    if not vals:
        return {"n": 0}
    def pct(q: float) -> float:
        return vals[min(len(vals) - 1, round(q * (len(vals) - 1)))]
    return {
        "n": len(vals),
        "mean": statistics.fmean(vals),
        "std": statistics.pstdev(vals) if len(vals) > 1 else 0.0,
        "p50": statistics.median(vals),
        "p90": pct(0.90),
        "p95": pct(0.95),
        "min": vals[0],
        "max": vals[-1],
    }


def _change_only(constraint: Constraint) -> GrammarConstraint | None:
    """The decision grammar restricted to its "change" branch (None for a JSON schema)."""
    if not isinstance(constraint, GrammarConstraint):
        return None
    text = constraint.lark.replace('start: "{" (keep | change) "}"', 'start: "{" change "}"')
    if text == constraint.lark:
        raise ValueError("the decision grammar's start rule changed; update bench._change_only")
    return GrammarConstraint(text, name=f"{constraint.name}-change-only")


def _parses(result: GenerationResult, model: type[BaseModel]) -> bool:
    """Whether an output parses into ``model`` (failures are counted, not raised)."""
    try:
        parse_output(result.text, model, result.finish_reason)
    except OutputParseError:
        return False
    return True


def _decode_rate(results: Sequence[GenerationResult]) -> float:
    """Aggregate decode speed: tokens after the first over the time after the first [tok/s]."""
    tokens = sum(max(r.output_tokens - 1, 0) for r in results)
    seconds = sum(max(r.latency_s - r.ttft_s, 0.0) for r in results)
    return tokens / seconds if seconds > 0 else 0.0


def bench_engine(
    backend: Backend,
    space: ParameterSpace,
    calls: int = 20,
    decision_max_tokens: int = 40,
    tuner_calls: int = 8,
    tuner_max_tokens: int = 64,
    load_s: float = 0.0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Time one backend (one constraint engine) and return its JSON-ready figures."""
    say = progress or (lambda _msg: None)
    prompts = decision_prompts(calls, seed=1, hints=BENCH_HINTS)
    grammar = decision_constraint(backend)
    # one untimed call warms caches (thread pools, grammar compile) so call 1 is not an outlier
    backend.generate(prompts[0].messages, constraint=grammar, max_tokens=decision_max_tokens)

    constrained: list[GenerationResult] = []
    free: list[GenerationResult] = []
    stepwise: list[GenerationResult] = []
    parsed = 0
    reset = getattr(backend, "reset_cache", None)
    can_batch = hasattr(backend, "fast_forward")
    for i, prompt in enumerate(prompts):
        say(f"decision {i + 1}/{len(prompts)}")
        if reset is not None:
            reset()  # every timed call reads its prompt from scratch: comparable ttft
        res = backend.generate(prompt.messages, constraint=grammar, max_tokens=decision_max_tokens)
        constrained.append(res)
        parsed += _parses(res, Decision)
        if reset is not None:
            reset()
        free.append(backend.generate(prompt.messages, constraint=None,
                                     max_tokens=decision_max_tokens))
        if can_batch:
            # the same grammar, one decode step per token (no batching of forced text); the
            # prompt is cached here, so only the decode part of this call is compared
            backend.fast_forward = False  # type: ignore[attr-defined]
            try:
                stepwise.append(backend.generate(prompt.messages, constraint=grammar,
                                                 max_tokens=decision_max_tokens))
            finally:
                backend.fast_forward = True  # type: ignore[attr-defined]

    # the model mostly answers "continue" on these windows; the "change" branch (free text
    # for the tuner) is what makes an answer long, so it is measured on its own
    change_only = _change_only(grammar)
    changes: list[GenerationResult] = []
    if change_only is not None:
        for i, prompt in enumerate(prompts[: max(2, len(prompts) // 2)]):
            say(f"decision (change branch) {i + 1}")
            res = backend.generate(prompt.messages, constraint=change_only,
                                   max_tokens=decision_max_tokens)
            changes.append(res)
            parsed_change = _parses(res, Decision)
            if not parsed_change:
                say(f"change answer did not parse: {res.text!r}")

    cached = _prefix_cached(backend, grammar, calls, decision_max_tokens, say)

    tuner: list[GenerationResult] = []
    tuner_parsed = 0
    levels = proposal_model(space, "levels")
    tuner_constraint = proposal_constraint(space, "levels")
    for i, prompt in enumerate(tuner_prompts(space, tuner_calls, seed=1)):
        say(f"tuner {i + 1}/{tuner_calls}")
        res = backend.generate(prompt.messages, constraint=tuner_constraint,
                               max_tokens=tuner_max_tokens)
        tuner.append(res)
        tuner_parsed += _parses(res, levels)

    rate_c, rate_u = _decode_rate(constrained), _decode_rate(free)
    rate_s = _decode_rate(stepwise) if stepwise else None
    return {
        "backend": backend.kind,
        "engine": getattr(backend, "engine", backend.kind),
        "model": backend.model_name,
        "threads": getattr(backend, "threads", None),
        "n_ctx": getattr(backend, "n_ctx", None),
        "cpu_count": os.cpu_count(),
        "calls": calls,
        "load_s": load_s,
        "tokens_per_s": {"constrained": rate_c, "unconstrained": rate_u,
                         "constrained_token_by_token": rate_s},
        "definitions": {
            "tokens_per_s": "output tokens after the first / time after the first token, summed "
                            "over the calls; constrained = the decision grammar with forced text "
                            "evaluated in one batch (the default), constrained_token_by_token = "
                            "the same grammar with one decode step per token",
            "ttft_s": "prompt evaluation (cold cache) until the first output token is known",
            "latency_s": "whole constrained decision call, mean/std over the calls",
            "prefix_cached": "run time: the same instruction (and hints) over new windows, "
                             "the prompt prefix kept from the call before",
        },
        "tokens_per_s_per_call": {
            "constrained": summarise([r.tokens_per_s for r in constrained]),
            "unconstrained": summarise([r.tokens_per_s for r in free]),
            "constrained_token_by_token": summarise([r.tokens_per_s for r in stepwise]),
        },
        "constrained_cost_pct": 100.0 * (1.0 - rate_c / rate_u) if rate_u > 0 else None,
        "constrained_cost_pct_token_by_token":
            100.0 * (1.0 - rate_s / rate_u) if rate_s is not None and rate_u > 0 else None,
        "sampled_tokens": summarise([r.extra.get("sampled_tokens", r.output_tokens)
                                     for r in constrained]),
        "forced_tokens": summarise([r.extra.get("forced_tokens", 0) for r in constrained]),
        "grammar_full_checks_per_answer": {
            "constrained": summarise([r.extra.get("grammar_full_checks", 0) for r in constrained]),
            "token_by_token": summarise([r.extra.get("grammar_full_checks", 0)
                                         for r in stepwise]),
        },
        "ttft_s": {
            "constrained": summarise([r.ttft_s for r in constrained]),
            "unconstrained": summarise([r.ttft_s for r in free]),
        },
        "latency_s": summarise([r.latency_s for r in constrained]),
        "prefix_cached": cached,
        "latency_s_unconstrained": summarise([r.latency_s for r in free]),
        "prompt_tokens": summarise([r.prompt_tokens for r in constrained]),
        "output_tokens": {
            "decision": summarise([r.output_tokens for r in constrained]),
            "decision_change_branch": summarise([r.output_tokens for r in changes]),
            "unconstrained": summarise([r.output_tokens for r in free]),
            "tuner": summarise([r.output_tokens for r in tuner]),
        },
        "parse_rate": {"decision": parsed / len(constrained),
                       "tuner": tuner_parsed / len(tuner) if tuner else None},
        "tuner": {"latency_s": summarise([r.latency_s for r in tuner]),
                  "ttft_s": summarise([r.ttft_s for r in tuner])},
        "decision_change_branch": {
            "latency_s": summarise([r.latency_s for r in changes]),
            "sampled_tokens": summarise([r.extra.get("sampled_tokens", r.output_tokens)
                                         for r in changes]),
            "parse_rate": (sum(_parses(r, Decision) for r in changes) / len(changes)
                           if changes else None),
        },
        "examples": {"decision": [r.text for r in constrained[:3]],
                     "decision_change_branch": [r.text for r in changes[:3]],
                     "tuner": [r.text for r in tuner[:3]]},
        "peak_rss_mb": peak_rss_mb(),
    }


def _prefix_cached(backend: Backend, grammar: Constraint, calls: int, max_tokens: int,
                   say: Callable[[str], None]) -> dict[str, Any]:
    """Decision calls as the stage makes them: two instructions, each over ``calls // 2`` new
    windows, nothing reset in between (the first call of each instruction pays the prefix)."""
    per_instruction = max(calls // 2, 2)
    results: list[GenerationResult] = []
    reset = getattr(backend, "reset_cache", None)
    if reset is not None:
        reset()
    for instruction in DECISION_INSTRUCTIONS[4:6]:
        prompts = decision_prompts(per_instruction, seed=2, hints=BENCH_HINTS,
                                   instructions=(instruction,))
        for i, prompt in enumerate(prompts):
            say(f"decision, prefix cached {len(results) + 1}/{2 * per_instruction}")
            res = backend.generate(prompt.messages, constraint=grammar, max_tokens=max_tokens)
            if i > 0:  # the first call of an instruction evaluates its prefix
                results.append(res)
    return {
        "latency_s": summarise([r.latency_s for r in results]),
        "ttft_s": summarise([r.ttft_s for r in results]),
        "prompt_tokens": summarise([r.prompt_tokens for r in results]),
        "prompt_eval_tokens": summarise([r.extra.get("prompt_eval_tokens", r.prompt_tokens)
                                         for r in results]),
    }


def _self_check(backend: Backend, space: ParameterSpace) -> dict[str, str]:
    """The first-use self-check of the decision and tuner constraints: "passed" or why not."""
    outcome: dict[str, str] = {}
    checks = [("decision", Decision, decision_constraint(backend),
               decision_prompts(1, seed=7)[0].messages),
              ("tuner", proposal_model(space, "levels"), proposal_constraint(space, "levels"),
               tuner_prompts(space, 1, seed=7)[0].messages)]
    for name, model, constraint, prompt in checks:
        try:
            self_check(backend, model, constraint, prompt)
            outcome[name] = "passed"
        except LLMError as exc:
            outcome[name] = f"failed: {type(exc).__name__}: {exc}"[:400]
    return outcome


def _engines_of(settings: BackendSettings, engines: Sequence[str] | None) -> list[str]:
    if settings.kind != "llamacpp":
        return [settings.constraint_engine if settings.kind == "llamacpp" else settings.kind]
    chosen = list(engines) if engines else list(ENGINES)
    unknown = [e for e in chosen if e not in ENGINES]
    if unknown:
        raise ValueError(f"unknown constraint engine(s) {unknown}; choose from {ENGINES}")
    # the profile's engine first: its figures are the top-level keys
    return sorted(chosen, key=lambda e: e != settings.constraint_engine)


def _summary(figures: dict[str, Any]) -> dict[str, Any]:
    return {
        "tokens_per_s": figures["tokens_per_s"],
        "latency_s": figures["latency_s"],
        "ttft_p50_s": figures["ttft_s"]["constrained"].get("p50"),
        "prefix_cached_latency_p50_s": figures["prefix_cached"]["latency_s"].get("p50"),
        "parse_rate": figures["parse_rate"],
        "load_s": figures["load_s"],
        "tuner_latency_p50_s": figures["tuner"]["latency_s"].get("p50"),
        "self_check": figures["self_check"],
    }


def _fastest_correct(compared: dict[str, dict[str, Any]]) -> str | None:
    """The engine that passed its self-check, parsed every answer and has the lowest mean
    decision latency (None when no engine qualifies)."""
    correct = [
        name for name, f in compared.items()
        if "error" not in f and all(v == "passed" for v in f["self_check"].values())
        and f["parse_rate"]["decision"] == 1.0 and f["parse_rate"]["tuner"] in (None, 1.0)
    ]
    return min(correct, key=lambda n: compared[n]["latency_s"]["mean"]) if correct else None


def bench_llm(
    settings: BackendSettings,
    space: ParameterSpace,
    calls: int = 20,
    decision_max_tokens: int = 40,
    tuner_calls: int = 8,
    tuner_max_tokens: int = 64,
    backend: Backend | None = None,
    progress: Callable[[str], None] | None = None,
    engines: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Benchmark each constraint engine (llama.cpp kind: ``llamacpp`` and ``outlines``; other
    kinds: the one backend). The top-level keys are the profile's engine's figures;
    ``engines`` holds every engine's summary, ``fastest_correct_engine`` the verdict."""
    say = progress or (lambda _msg: None)
    names = ["given"] if backend is not None else _engines_of(settings, engines)
    compared: dict[str, dict[str, Any]] = {}
    full: dict[str, dict[str, Any]] = {}
    for name in names:
        t0 = time.perf_counter()
        try:
            engine_backend = backend or make_backend(
                settings.model_copy(update={"constraint_engine": name})
                if settings.kind == "llamacpp" else settings)
        except LLMError as exc:
            compared[name] = {"error": f"{type(exc).__name__}: {exc}"}
            say(f"{name}: not available ({exc})")
            continue
        load_s = time.perf_counter() - t0
        say(f"{name}: self-check")
        checked = _self_check(engine_backend, space)
        figures = bench_engine(engine_backend, space, calls, decision_max_tokens, tuner_calls,
                               tuner_max_tokens, load_s=load_s,
                               progress=lambda msg, n=name: say(f"{n}: {msg}"))
        figures["self_check"] = checked
        full[name] = figures
        compared[name] = _summary(figures)
    if not full:
        raise LLMError("no constraint engine could run: " + "; ".join(
            f"{n}: {c['error']}" for n, c in compared.items()))
    result = dict(next(iter(full.values())))
    result["engines"] = compared
    result["fastest_correct_engine"] = _fastest_correct(compared)
    return result
