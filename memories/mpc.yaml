# MPC memories: which parameter moves which behaviour, in driving-school style.
# `behaviour` lists the requests a memory serves (retrieval scores the closest phrase).
# `moves` is declarative: a level name (low/normal/high), min, max, default, a number, or
# from_instruction (copy the number the instruction gives). The parameter space turns levels
# into numbers, so a small model only picks memories and copies numbers.
kind: mpc
memories:
  - id: wall_safety_margin
    behaviour:
      - stay away from the walls
      - keep a safe distance from the track boundaries
      - do not get close to the walls
    text: track_safety_margin is the distance the plan keeps from each wall; raise it to keep the car away from the walls, or set it to the distance asked for.
    moves: {track_safety_margin: from_instruction}
    defaults: {track_safety_margin: 0.5}  # [m] "stay away from the walls" with no number
  - id: centerline
    behaviour:
      - drive on the centerline
      - stay in the middle of the track
      - keep to the center of the road
    text: The largest track_safety_margin squeezes the allowed corridor toward the middle of the track (the guard trims it to what the narrowest part of the track allows), and a low qn stops the racing line from pulling the car sideways.
    moves: {track_safety_margin: max, qn: low}
  - id: racing_line
    behaviour:
      - follow the racing line
      - stick to the optimal racing line
      - track the reference line closely
    text: qn weighs the lateral distance to the racing line and qalpha the heading error; raise both to hold the line.
    moves: {qn: high, qalpha: high}
  - id: reference_speed
    behaviour:
      - drive at a given speed
      - hold a target velocity of X m/s
      - keep the speed at exactly this many metres per second
    text: Put v_max at the speed the instruction asks for and raise qv so the planner tracks that speed tightly.
    moves: {v_max: from_instruction, qv: high}
  - id: faster
    behaviour:
      - drive faster
      - go fast, race, push the car
      - increase the speed
    text: Speed needs a high v_max, a strong a_max for acceleration and a high alat_max so corners are taken quicker; a speed to exceed becomes v_min.
    moves: {v_max: max, v_min: from_instruction, a_max: high, alat_max: high, qv: high}
    defaults: {v_min: 0.0}  # [m/s] "drive faster" with no number: no lower bound
  - id: slower
    behaviour:
      - drive slower
      - slow down and be careful
      - reduce the speed
    text: Lower v_max to the speed given (or a small one) and soften a_max and alat_max so the car drives calmly.
    moves: {v_max: from_instruction, a_max: low, alat_max: low}
  - id: reverse
    behaviour:
      - drive backwards
      - reverse the car
      - go in reverse at a negative speed
    text: A negative v_max makes the car drive backwards; v_min must go down to its minimum so the reverse speed is allowed, and a high qv holds the speed.
    moves: {v_max: from_instruction, v_min: min, qv: high}
    defaults: {v_max: -1.0}  # [m/s] "reverse the car" with no number; a given 1 m/s means -1
  - id: stop
    behaviour:
      - stop the car
      - do not move, stand still
      - halt and stay where you are
    text: To stand still, pin the speed range around zero (v_min -0.25, v_max 0.25 m/s), brake firmly and track the speed tightly.
    moves: {v_min: -0.25, v_max: 0.25, a_min: high, qv: high}
  - id: smooth
    behaviour:
      - drive smoothly
      - drive comfortably without jerks
      - make the ride gentle
    text: Smooth driving comes from penalising steering rate (qddelta) and acceleration (qac), small acceleration and braking limits, and taking corners with the least lateral acceleration.
    moves: {qddelta: high, qac: high, alat_max: min, a_max: low, a_min: low}
  - id: no_weaving
    behaviour:
      - stop oscillating
      - stop weaving from side to side
      - drive straight without swerving
    text: Weaving is damped by a higher heading weight qalpha and a higher steering-rate weight qddelta.
    moves: {qalpha: high, qddelta: high}
  - id: oscillate
    behaviour:
      - oscillate
      - weave or zig-zag on purpose
      - swing from side to side
    text: Low damping lets the car weave; drop qalpha and qddelta and keep qn low so the line does not straighten it out.
    moves: {qalpha: low, qddelta: low, qn: low}
  - id: gentle_braking
    behaviour:
      - brake gently
      - accelerate gently
      - avoid hard braking
    text: a_min is the strongest braking and a_max the strongest acceleration; a small size of both with a high qac gives gentle speed changes.
    moves: {a_min: low, a_max: low, qac: high}
  - id: near_wall
    behaviour:
      - drive close to a wall
      - hug the wall
      - drive near the left or right boundary
    text: A small track_safety_margin lets the plan come close to the walls, and a low qn lets the car leave the racing line toward a wall.
    moves: {track_safety_margin: low, qn: low}
  - id: corner_speed
    behaviour:
      - corner faster
      - take the curves quicker
    text: alat_max bounds the lateral acceleration in curves; raising it allows more speed through corners.
    moves: {alat_max: high}
  - id: drive_normally
    behaviour:
      - drive normally
      - default driving
      - reset to normal behaviour
    text: Normal driving uses the default value of every parameter.
    moves: {qv: default, qn: default, qalpha: default, qddelta: default, v_min: default, v_max: default, track_safety_margin: default}
