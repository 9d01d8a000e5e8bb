"""Embed the guard in your own control loop (no simulator, no model needed).

Your controller keeps running at its own rate and reads its tunables from a ParameterStore;
whatever proposes new values (a language model, a web UI, a script) goes through the guard,
which coerces, rate-limits, projects into the declared space and checks feasibility from the
current state. Only the guard's verdicts can be committed, and a commit swaps the whole set
atomically between two control steps.

Run: python examples/embed_guard.py
"""

from __future__ import annotations

import json

from policyllm import FeasibilityContext, Guard, ParameterSpace, ParameterStore

# A small parameter space of someone else's cruise controller, declared inline (a YAML file
# with the same content works too: policyllm.load_parameter_space("my_space.yaml")).
SPACE = ParameterSpace.model_validate({
    "parameters": {
        "kp": {"unit": "1/s", "min": 0.1, "max": 5.0, "default": 1.0, "max_step": 1.0,
               "description": "speed-error gain"},
        "v_min": {"unit": "m/s", "min": -2.0, "max": 5.0, "default": 0.0},
        "v_max": {"unit": "m/s", "min": -1.5, "max": 6.0, "default": 3.0},
        "a_min": {"unit": "m/s^2", "min": -6.0, "max": 0.0, "default": -3.0},
        "a_max": {"unit": "m/s^2", "min": 0.0, "max": 4.0, "default": 2.0},
    },
    "relations": ["v_min + 0.5 <= v_max"],
})


def control_step(speed_mps: float, params: dict[str, float], dt_s: float) -> float:
    """Your controller: a clamped P controller toward v_max (stands in for an MPC)."""
    accel = params["kp"] * (params["v_max"] - speed_mps)
    accel = min(max(accel, params["a_min"]), params["a_max"])
    return speed_mps + accel * dt_s


def main() -> None:
    guard = Guard(SPACE)
    store = ParameterStore(guard)  # starts from the declared defaults
    # proposals as a model would write them: some fine, some not
    incoming = {
        1.0: '{"v_max": 4.5, "kp": 1.5}',  # fine
        2.0: '{"kp": 40, "v_max": 2.0}',  # kp far outside its range and its max_step
        3.0: '{"v_min": 3.0, "v_max": 3.0, "warp": 9}',  # breaks a relation, unknown key
        4.0: '{"v_max": NaN}',  # not JSON a controller could use
    }
    speed, dt = 0.0, 0.05  # [m/s], [s]: a 20 Hz loop
    for step in range(int(5.0 / dt)):
        t = step * dt
        params = store.values  # one atomic read per step: never half an update
        speed = control_step(speed, dict(params), dt)
        raw = incoming.pop(round(t, 2), None)
        if raw is None:
            continue
        try:
            proposal = json.loads(raw)
        except json.JSONDecodeError:
            proposal = {"v_max": raw}  # the guard drops what is not a number, with a reason
        # the car's state for the feasibility check: speed now, lane half-widths
        context = FeasibilityContext(speed_mps=speed, lateral_offset_m=0.0,
                                     half_width_left_m=1.0, half_width_right_m=1.0)
        verdict = store.submit(proposal, context)  # review + commit as one atomic step
        print(f"t={t:.2f}s speed {speed:.2f} m/s  proposal {raw}")
        print(f"  verdict: {verdict.status} - {verdict.reason}")
        for key, why in verdict.dropped.items():
            print(f"  dropped {key}: {why}")
        for name, change in verdict.changes.items():
            if change.reason != "as proposed":
                print(f"  {name}: proposed {change.proposed} -> {change.committed:g} "
                      f"({change.reason})")
        print(f"  in force now (version {store.version}): {dict(store.values)}")
    assert SPACE.contains(dict(store.values))
    print(f"final speed {speed:.2f} m/s; every committed set stayed inside the space")


if __name__ == "__main__":
    main()
