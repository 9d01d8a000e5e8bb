# Cautious driving: tighter ranges so no proposal can make the car fast or aggressive.
# Speeds stay within [0, 2.5] m/s, accelerations are gentle, and at least 0.2 m is kept from walls.
name: cautious
description: slow, gentle driving with a wide berth to the walls; no reversing
behaviours: builtin:behaviours
parameters:
  parameters:
    qv: {slot: speed_weight, unit: "-", min: 0.5, max: 10.0, default: 2.0, max_step: 4.0,
         description: weight on speed error, levels: {low: 0.5, normal: 2.0, high: 8.0}}
    qn: {slot: lateral_weight, unit: "-", min: 1.0, max: 200.0, default: 20.0,
         description: weight on lateral offset to the line, levels: {low: 5.0, normal: 20.0, high: 100.0}}
    qalpha: {slot: heading_weight, unit: "-", min: 1.0, max: 100.0, default: 10.0,
             description: weight on heading error, levels: {low: 2.0, normal: 10.0, high: 40.0}}
    qac: {slot: accel_weight, unit: "-", min: 0.05, max: 10.0, default: 0.5,
          description: weight on acceleration, levels: {low: 0.05, normal: 0.5, high: 5.0}}
    qddelta: {slot: steer_rate_weight, unit: "-", min: 0.5, max: 50.0, default: 2.0,
              description: weight on steering rate, levels: {low: 0.5, normal: 2.0, high: 20.0}}
    alat_max: {slot: lateral_accel_upper, unit: m/s^2, min: 0.5, max: 4.0, default: 3.0,
               description: largest lateral acceleration, levels: {low: 1.0, normal: 3.0, high: 4.0}}
    a_min: {slot: accel_lower, unit: m/s^2, min: -4.0, max: 0.0, default: -2.0, max_step: 1.0,
            description: strongest braking (negative), levels: {low: -1.0, normal: -2.0, high: -4.0}}
    a_max: {slot: accel_upper, unit: m/s^2, min: 0.0, max: 2.0, default: 1.5, max_step: 0.5,
            description: strongest acceleration, levels: {low: 0.5, normal: 1.5, high: 2.0}}
    v_min: {slot: speed_lower, unit: m/s, min: 0.0, max: 2.0, default: 0.0, max_step: 1.0,
            description: lowest speed (no reversing in this profile)}
    v_max: {slot: speed_upper, unit: m/s, min: 0.5, max: 2.5, default: 2.0, max_step: 1.0,
            description: highest speed}
    track_safety_margin: {slot: wall_margin, unit: m, min: 0.2, max: 0.8, default: 0.3,
                          description: distance kept from each wall,
                          levels: {low: 0.2, normal: 0.3, high: 0.6}}
  relations:
    - v_min + 0.5 <= v_max
    - a_min <= 0
    - 0 <= a_max
decision: {mode: compiled, period_s: 2.0}
tuner: {form: levels, top_k: 3}
