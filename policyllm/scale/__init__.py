"""Sweeps past one machine: episodes, and a runner that runs them serially, on a local process
pool or on Ray actors, with the same results for any worker count."""

from .decision import DecisionSetup, parallel_decision_report
from .episode import TIMING_COLUMNS, ControlWorker, Episode, ModelChoice, control_instruction_ids
from .runner import EpisodeOutcome, run_episodes, run_rows
from .safety import parallel_safety_report
from .sweep import SweepSpec, SweepSpecError, load_sweep_spec, results_table, sweep_episodes

__all__ = [
    "TIMING_COLUMNS",
    "ControlWorker",
    "DecisionSetup",
    "Episode",
    "EpisodeOutcome",
    "ModelChoice",
    "SweepSpec",
    "SweepSpecError",
    "control_instruction_ids",
    "load_sweep_spec",
    "parallel_decision_report",
    "parallel_safety_report",
    "results_table",
    "run_episodes",
    "run_rows",
    "sweep_episodes",
]
