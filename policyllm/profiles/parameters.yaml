# The default parameter space: the eleven tunables of the kinematic Frenet MPC.
# Ranges are inclusive; every default lies inside its range and satisfies every relation.
# `slot` binds the parameter to the MPC input it feeds (policyllm.spec.slots): the MPC and the
# guard's feasibility model read the parameters only through these bindings.
# `levels` are named settings a typed ("levels") tuner proposal may pick instead of a number.
parameters:
  qv:
    slot: speed_weight
    unit: "-"
    min: 0.0
    max: 20.0
    default: 2.0
    max_step: 20.0
    description: weight on speed error (v - v_ref)^2; higher tracks the reference speed tighter
    levels: {low: 0.5, normal: 2.0, high: 10.0}
  qn:
    slot: lateral_weight
    unit: "-"
    min: 0.0
    max: 200.0
    default: 10.0
    description: weight on lateral distance to the racing line n^2; higher keeps the car on the line
    levels: {low: 1.0, normal: 10.0, high: 100.0}
  qalpha:
    slot: heading_weight
    unit: "-"
    min: 0.0
    max: 100.0
    default: 5.0
    description: weight on heading error to the line; higher damps weaving
    levels: {low: 1.0, normal: 5.0, high: 40.0}
  qac:
    slot: accel_weight
    unit: "-"
    min: 0.0
    max: 10.0
    default: 0.05
    description: weight on longitudinal acceleration a^2; higher gives gentler speed changes
    levels: {low: 0.01, normal: 0.05, high: 2.0}
  qddelta:
    slot: steer_rate_weight
    unit: "-"
    min: 0.0
    max: 50.0
    default: 0.5
    description: weight on steering rate; higher gives smoother steering
    levels: {low: 0.1, normal: 0.5, high: 10.0}
  alat_max:
    slot: lateral_accel_upper
    unit: m/s^2
    min: 0.5
    max: 12.0
    default: 6.0
    description: largest lateral acceleration the plan may use
    levels: {low: 2.0, normal: 6.0, high: 10.0}
  a_min:
    slot: accel_lower
    unit: m/s^2
    min: -10.0
    max: 0.0
    default: -4.0
    description: strongest braking (negative)
    levels: {low: -1.0, normal: -4.0, high: -8.0}
  a_max:
    slot: accel_upper
    unit: m/s^2
    min: 0.0
    max: 10.0
    default: 3.0
    description: strongest forward acceleration
    levels: {low: 1.0, normal: 3.0, high: 6.0}
  v_min:
    slot: speed_lower
    unit: m/s
    min: -3.0
    max: 8.0
    default: 0.0
    description: lowest speed allowed; negative values allow reversing
  v_max:
    slot: speed_upper
    unit: m/s
    min: -2.5
    max: 8.5
    default: 4.0
    description: highest speed allowed; a negative value makes the car drive backwards
  track_safety_margin:
    slot: wall_margin
    unit: m
    min: 0.0
    max: 1.0
    default: 0.15
    description: distance kept from each wall; higher keeps the car nearer the middle of the track
    levels: {low: 0.05, normal: 0.15, high: 0.5}
relations:
  - v_min + 0.5 <= v_max
  - a_min <= 0
  - 0 <= a_max
