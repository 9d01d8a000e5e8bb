# invalid: `top_speed` feeds no MPC slot (the MPC would ignore it), and nothing feeds the
# MPC's `speed_upper` slot, so the speed would have no upper bound the tuner could set
name: unbound-parameter
parameters:
  parameters:
    qv: {slot: speed_weight, unit: "-", min: 0.0, max: 20.0, default: 2.0}
    qn: {slot: lateral_weight, unit: "-", min: 0.0, max: 200.0, default: 10.0}
    qalpha: {slot: heading_weight, unit: "-", min: 0.0, max: 100.0, default: 5.0}
    qac: {slot: accel_weight, unit: "-", min: 0.0, max: 10.0, default: 0.05}
    qddelta: {slot: steer_rate_weight, unit: "-", min: 0.0, max: 50.0, default: 0.5}
    alat_max: {slot: lateral_accel_upper, unit: m/s^2, min: 0.5, max: 12.0, default: 6.0}
    a_min: {slot: accel_lower, unit: m/s^2, min: -10.0, max: 0.0, default: -4.0}
    a_max: {slot: accel_upper, unit: m/s^2, min: 0.0, max: 10.0, default: 3.0}
    v_min: {slot: speed_lower, unit: m/s, min: -3.0, max: 8.0, default: 0.0}
    top_speed: {unit: m/s, min: -2.5, max: 8.5, default: 4.0}
    track_safety_margin: {slot: wall_margin, unit: m, min: 0.0, max: 1.0, default: 0.15}
