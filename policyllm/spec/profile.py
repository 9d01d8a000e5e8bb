"""The driving profile: one YAML file that declares everything a run needs."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..behaviours import BehaviourSpec
from .parameters import ParameterSpace
from .ros import RosSettings

F1TENTH_FRICTION_MU = 1.0489  # tyre-road friction of the F1TENTH-gym car [-]
GRAVITY_MPS2 = 9.81  # [m/s^2]
# share of the friction limit a plan may use sideways: the kinematic plan knows no tyre slip
# and no braking in the turn, so at the full mu * g the real car slides wide [-]
GRIP_SHARE = 0.8

__all__ = [
    "MPCSettings",
    "SimSettings",
    "DecisionSettings",
    "TunerSettings",
    "IntentCheckSettings",
    "MemorySettings",
    "BackendSettings",
    "Profile",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class MPCSettings(_Section):
    """Kinematic Frenet MPC settings (not tunable at run time)."""

    horizon: int = Field(40, ge=2, le=400, description="prediction steps N")
    dt_s: float = Field(0.05, gt=0, le=1.0, description="step length [s]")
    rate_hz: float = Field(20.0, gt=0, le=1000, description="control rate [Hz]")
    solver: Literal["fatrop", "sqp_qrqp", "ipopt", "rti"] = "rti"
    max_failures_before_brake: int = Field(3, ge=1, description="failed solves before braking")
    wheelbase_m: float = Field(0.33, gt=0, description="[m]")
    max_steer_rad: float = Field(0.4, gt=0, lt=1.5, description="[rad]")
    max_steer_rate_radps: float = Field(3.2, gt=0, description="[rad/s]")
    car_width_m: float = Field(
        0.30, gt=0, lt=2.0, description="body width [m]; the plan keeps half of it off the walls"
    )
    max_lateral_accel_mps2: float | None = Field(
        None, gt=0, le=50,
        description="the car's usable grip [m/s^2]: the guard refuses a lateral_accel_upper "
        "above it (None in a profile: 0.8 * mu * g of the simulated car, sim.friction_mu or "
        "the F1TENTH 1.0489)",
    )
    rollout_check: bool = Field(
        False,
        description="the guard drives a candidate set in closed loop on the simulated car "
        "(the sim section's model) before a commit, from the car's state, into the track's "
        "hardest corners and over a lap from the start line, and repairs or refuses a set that "
        "comes near a wall or fails a solve (policyllm.guard.rollout); it costs about 0.3-2 s "
        "per new set (up to five sets in a review) in the guard's worker, "
        "so it is off unless the profile asks for it (eval safety switches it on)",
    )
    reference_speed: Literal["profile", "constant"] = Field(
        "profile",
        description="profile: the map's velocity profile (scaled to the upper speed bound, "
        "the speed_upper slot) or the track's computed one; constant: the upper speed bound "
        "everywhere; the tunables' limits act on top",
    )


class SimSettings(_Section):
    """The simulated car (the MPC always plans with its kinematic model)."""

    model: Literal["kinematic", "single_track"] = Field(
        "single_track",
        description="kinematic: the MPC's own bicycle; single_track: dynamic car with tyres "
        "(F1TENTH-gym 1:10 parameters)",
    )
    tyres: Literal["linear", "pacejka"] = Field(
        "linear", description="single_track tyre model: friction-limited linear or Pacejka"
    )
    delay_s: float = Field(0.02, ge=0, le=0.5, description="actuation delay [s]")
    friction_mu: float | None = Field(
        None, gt=0, le=3, description="single_track tyre-road friction (None: F1TENTH 1.0489)"
    )


class DecisionSettings(_Section):
    """How often and how the decision stage judges the state window."""

    mode: Literal["compiled", "llm"] = "compiled"
    period_s: float = Field(2.0, gt=0, description="seconds between decisions [s]")
    window_s: float = Field(2.0, gt=0, description="length of the state window [s]")
    samples: int = Field(10, ge=2, le=200, description="samples in the window")
    rag: bool = True
    top_k: int = Field(3, ge=0, le=50)
    timeout_s: float = Field(20.0, gt=0)
    cache_dir: Path | None = None
    min_match: float = Field(
        0.3, ge=0, le=1,
        description="compiled mode: below this retrieval similarity no behaviour fits the "
        "instruction, and the model judges every window instead",
    )
    choice_margin: float = Field(
        0.15, ge=0, le=2,
        description="compiled mode: behaviours scoring within this of the best match are "
        "offered to the model (at most top_k); a clear winner needs no model call",
    )


class TunerSettings(_Section):
    """How the tuner proposes parameters."""

    form: Literal["numeric", "levels"] = "levels"
    top_k: int = Field(3, ge=0, le=50)
    choice_margin: float = Field(
        0.15, ge=0, le=2,
        description="levels form: retrieved memories scoring within this of the best are "
        "offered to the model (at most top_k); a clear winner needs no model choice",
    )
    timeout_s: float = Field(30.0, gt=0)
    max_tokens: int = Field(160, ge=8, le=4096)


class IntentCheckSettings(_Section):
    """The post-commit intent check (:mod:`policyllm.stages.intent_check`): after a tuner
    commit, the compiled behaviour must hold over the state window within ``within_s``;
    otherwise the next retrieved memory is tried, then the model, at most ``max_attempts``
    commits per instruction in all."""

    enabled: bool = True
    within_s: float = Field(
        6.0, gt=0, le=120,
        description="seconds after a commit by which the behaviour must hold [s] (a behaviour's "
        "own reached_within_s overrides it)")
    max_attempts: int = Field(3, ge=1, le=10,
                              description="commits tried per instruction, the first included")
    check_every_s: float = Field(0.5, gt=0, le=10,
                                 description="how often the behaviour is checked [s] simulated")


class MemorySettings(_Section):
    """Memory files for retrieval; built-in files are included unless switched off."""

    include_builtin: bool = True
    hints: list[Path] = Field(default_factory=list)
    mpc: list[Path] = Field(default_factory=list)


class BackendSettings(_Section):
    """Which language model backend runs the stages."""

    kind: Literal["llamacpp", "openai", "scripted"] = "llamacpp"
    model: str = Field("builtin", description="'builtin', a GGUF path, or a served model name")
    adapter: str | None = Field(
        None, description="llamacpp: a LoRA adapter GGUF (policyllm train) applied to the model")
    threads: int | None = Field(None, ge=1, le=256)
    n_ctx: int = Field(4096, ge=256, le=131072)
    base_url: str | None = None
    api_key_env: str | None = Field(None, description="environment variable holding the API key")
    temperature: float = Field(0.0, ge=0, le=2)
    seed: int = 0
    timeout_s: float = Field(30.0, gt=0)
    constraint_engine: Literal["llamacpp", "outlines"] = Field(
        "llamacpp", description="kind llamacpp: who applies the output constraint (outlines "
                                "needs the [outlines] extra)")
    structured_output: Literal["auto", "json_schema", "json_object", "grammar"] = Field(
        "auto", description="kind openai: how the constraint is sent; auto negotiates it at "
                            "the first-use self-check")


class Profile(_Section):
    """A complete driving profile."""

    name: str
    description: str = ""
    parameters: ParameterSpace
    mpc: MPCSettings = Field(default_factory=MPCSettings)
    sim: SimSettings = Field(default_factory=SimSettings)
    decision: DecisionSettings = Field(default_factory=DecisionSettings)
    tuner: TunerSettings = Field(default_factory=TunerSettings)
    intent_check: IntentCheckSettings = Field(default_factory=IntentCheckSettings)
    memories: MemorySettings = Field(default_factory=MemorySettings)
    backend: BackendSettings = Field(default_factory=BackendSettings)
    behaviours: dict[str, BehaviourSpec] = Field(default_factory=dict)
    ros: RosSettings = Field(default_factory=RosSettings)
    source: Path | None = Field(None, exclude=True, description="file the profile came from")

    @model_validator(mode="after")
    def _grip_from_friction(self) -> Profile:
        """The MPC's grip, when the profile leaves it open: mu * g of the simulated car."""
        if self.mpc.max_lateral_accel_mps2 is None:
            mu = self.sim.friction_mu if self.sim.friction_mu is not None else F1TENTH_FRICTION_MU
            grip = GRIP_SHARE * mu * GRAVITY_MPS2
            self.mpc = self.mpc.model_copy(update={"max_lateral_accel_mps2": grip})
        return self

    @model_validator(mode="after")
    def _ros_names_known(self) -> Profile:
        unknown = sorted(set(self.ros.parameters) - set(self.parameters.parameters))
        if unknown:
            raise ValueError(f"ros.parameters maps names the parameter space does not declare: "
                             f"{unknown}")
        return self
