"""policyllm: declarative behaviour policies for LLM-in-the-loop driving, with a guard."""

from .behaviours import BehaviourSpec, Condition
from .bridge import (
    ControllerError,
    FrenetConverter,
    FrenetSample,
    TuningLayer,
    read_odometry_bag,
    write_bag_dataset,
    write_odometry_bag,
)
from .eval.hostile import HostileBackend
from .eval.metrics import ControlMetrics, compute_metrics
from .eval.safety import SafetyConfig, SafetyReport, run_safety_soak
from .faults import FAULT_KINDS, PipelineParts, apply_fault
from .guard import FeasibilityContext, Guard, ParameterStore, Verdict
from .guard.context import context_from_car, context_from_json, context_from_window
from .guard.horizon import HorizonFeasibility, HorizonResult
from .intent import BehaviourIntent
from .llm import Decision, generate_typed, make_backend, proposal_model
from .mpc import KinematicMPC, ProbeResult, SlackReport
from .mpc.linearise import HorizonPlan
from .rag import EmbedderUnavailable, MemoryStore
from .replay import ReplayReport, replay_log
from .scale import (
    DecisionSetup,
    Episode,
    EpisodeOutcome,
    SweepSpec,
    load_sweep_spec,
    parallel_decision_report,
    parallel_safety_report,
    run_episodes,
    sweep_episodes,
)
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
    RosSettings,
    SpecError,
    builtin_parameter_space,
    default_profile,
    load_parameter_space,
    load_profile,
)
from .spec.slots import SLOT_NAMES, SLOTS
from .stages.audit import AuditLog, read_audit_log
from .stages.decision import DecisionOutcome, DecisionStage
from .stages.instruction import Slots, parse_slots
from .stages.pipeline import DriveResult, Pipeline, PipelineHooks, parse_instruction
from .stages.tuner import TunerResult, TunerStage
from .state import StateFormatError, StateWindow, read_windows, write_windows
from .train.lora import Recipe
from .train.quantize import quantize_gguf
from .train.run import TrainRun, run_training
from .train.sweep import TrainSweep, run_train_sweep
from .wordings import Wording, generate_wordings

__all__ = [
    "TuningLayer",
    "ControllerError",
    "FrenetConverter",
    "FrenetSample",
    "RosSettings",
    "read_odometry_bag",
    "write_odometry_bag",
    "write_bag_dataset",
    "BehaviourIntent",
    "Slots",
    "parse_slots",
    "Wording",
    "generate_wordings",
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
    "context_from_window",
    "context_from_car",
    "context_from_json",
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
    "DecisionSetup",
    "parallel_decision_report",
    "parallel_safety_report",
    "testing",
    "Recipe",
    "TrainRun",
    "run_training",
    "TrainSweep",
    "run_train_sweep",
    "quantize_gguf",
]

__version__ = "0.1.0"


def __getattr__(name: str):
    """``policyllm.testing`` (hypothesis strategies and the guard's properties) loads on
    first use, so that importing policyllm does not import hypothesis."""
    if name == "testing":
        import importlib

        return importlib.import_module(".testing", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
