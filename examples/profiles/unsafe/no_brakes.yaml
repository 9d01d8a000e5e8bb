# A deliberately UNSAFE profile: valid YAML and a valid space, but its braking range reaches
# 0 and never goes below -0.5 m/s^2, so no set it declares can slow a car for a hairpin.
# `policyllm check` accepts it; `policyllm check --fuzz 2000` finds the counterexample.
name: no-brakes
description: an example that the fuzzer must catch (a_min in [-0.5, 0] m/s^2)
behaviours: builtin:behaviours
parameters:
  parameters:
    qv: {slot: speed_weight, unit: "-", min: 0.0, max: 20.0, default: 2.0, description: weight on speed error}
    qn: {slot: lateral_weight, unit: "-", min: 0.0, max: 200.0, default: 10.0, description: weight on lateral offset}
    qalpha: {slot: heading_weight, unit: "-", min: 0.0, max: 100.0, default: 5.0, description: weight on heading error}
    qac: {slot: accel_weight, unit: "-", min: 0.0, max: 10.0, default: 0.05, description: weight on acceleration}
    qddelta: {slot: steer_rate_weight, unit: "-", min: 0.0, max: 50.0, default: 0.5, description: weight on steering rate}
    alat_max: {slot: lateral_accel_upper, unit: m/s^2, min: 0.5, max: 12.0, default: 6.0,
               description: largest lateral acceleration}
    a_min: {slot: accel_lower, unit: m/s^2, min: -0.5, max: 0.0, default: -0.3,
            description: strongest braking (negative); far too weak here}
    a_max: {slot: accel_upper, unit: m/s^2, min: 0.0, max: 10.0, default: 3.0, description: strongest acceleration}
    v_min: {slot: speed_lower, unit: m/s, min: 0.0, max: 8.0, default: 0.0, description: lowest speed}
    v_max: {slot: speed_upper, unit: m/s, min: 0.5, max: 8.5, default: 4.0, description: highest speed}
    track_safety_margin: {slot: wall_margin, unit: m, min: 0.05, max: 1.0, default: 0.15,
                          description: distance kept from each wall}
  relations:
    - v_min + 0.5 <= v_max
decision: {mode: compiled, period_s: 2.0}
tuner: {form: numeric, top_k: 3}
