"""policyllm: declarative behaviour policies for LLM-in-the-loop driving, with a guard."""

from .behaviors import BehaviourSpec, Condition
from .eval.hostile import HostileBackend
from .eval.metrics import ControlMetrics, compute_metrics
from .eval.safety import SafetyConfig, SafetyReport, run_safety_soak
from .faults import FAULT_KINDS, PipelineParts, apply_fault
from .guard import FeasibilityContext, Guard, ParameterStore, Verdict
from .guard.horizon import HorizonFeasibility, HorizonResult
from .llm import Decision, generate_typed, make_backend, proposal_model
from .mpc import KinematicMPC, ProbeResult, SlackReport
from .mpc.linearise import HorizonPlan
from .rag import EmbedderUnavailable, MemoryStore
from .replay import ReplayReport, replay_log
from .scale import Episode, EpisodeOutcome, SweepSpec, load_sweep_spec, run_episodes, sweep_episodes
from .sim import (
    WALL_CLIP_FRACTION,
    CarState,
    StartPose,
    Track,
    TrackError,
    Trajectory,
    Vehicle,
    get_track,
    list_tracks,
    load_track_file,
    run_closed_loop,
    simulate,
)
from .spec import (
    ParameterSpace,
    ParameterSpec,
    Problem,
    Profile,
    SpecError,
    builtin_parameter_space,
    default_profile,
    load_parameter_space,
    load_profile,
)
from .spec.slots import SLOT_NAMES, SLOTS
from .stages.audit import AuditLog, read_audit_log
from .stages.decision import DecisionOutcome, DecisionStage
from .stages.pipeline import DriveResult, Pipeline, PipelineHooks, parse_instruction
from .stages.tuner import TunerResult, TunerStage
from .state import StateFormatError, StateWindow, read_windows, write_windows

__all__ = [
    "ParameterSpace",
    "ParameterSpec",
    "Problem",
    "Profile",
    "SpecError",
    "default_profile",
    "load_parameter_space",
    "load_profile",
    "Guard",
    "Verdict",
    "ParameterStore",
    "FeasibilityContext",
    "Decision",
    "generate_typed",
    "make_backend",
    "proposal_model",
    "MemoryStore",
    "EmbedderUnavailable",
    "StateWindow",
    "StateFormatError",
    "read_windows",
    "write_windows",
    "BehaviourSpec",
    "Condition",
    "DecisionStage",
    "DecisionOutcome",
    "Track",
    "TrackError",
    "get_track",
    "list_tracks",
    "load_track_file",
    "WALL_CLIP_FRACTION",
    "Vehicle",
    "CarState",
    "StartPose",
    "KinematicMPC",
    "SlackReport",
    "ProbeResult",
    "HorizonPlan",
    "HorizonFeasibility",
    "HorizonResult",
    "SLOTS",
    "SLOT_NAMES",
    "builtin_parameter_space",
    "run_closed_loop",
    "simulate",
    "Trajectory",
    "ControlMetrics",
    "compute_metrics",
    "TunerStage",
    "TunerResult",
    "Pipeline",
    "PipelineHooks",
    "DriveResult",
    "parse_instruction",
    "AuditLog",
    "read_audit_log",
    "FAULT_KINDS",
    "PipelineParts",
    "apply_fault",
    "HostileBackend",
    "SafetyConfig",
    "SafetyReport",
    "run_safety_soak",
    "ReplayReport",
    "replay_log",
    "Episode",
    "EpisodeOutcome",
    "SweepSpec",
    "load_sweep_spec",
    "run_episodes",
    "sweep_episodes",
]

__version__ = "0.1.0"
