# The built-in behaviour library with the project's own, stricter definitions of the paper's
# eight benchmark behaviours (policyllm/eval/checks.py PROJECT_CHECKS, `--checks project`):
# stop uses the mean *magnitude* of the speeds (a car rocking back and forth is not standing
# still), reverse needs mean s_speed < -0.1, a standing car is not on the centerline, the racing
# line needs every sample within 0.3 m, oscillation counts |d_pos| from the centerline. Every
# other behaviour is the same as in behaviours.yaml (the default, with the paper's published
# definitions). Use it with examples/profiles/project.yaml.
# The built-in behaviour library: what each instruction means, stated exactly over the state
# window (see policyllm/state/features.py for the feature vocabulary and units).
#
# A condition is {feature, op, threshold, over}: `over` is mean/min/max/last of the window, or
# every/any sample. A threshold is a number or the name of a parameter copied from the
# instruction. The numbers are written once, below, and referred to by YAML alias.
thresholds:
  moving_speed: &moving_speed 0.1        # [m/s] |speed| below this: standing still
  reversing_speed: &reversing_speed -0.1 # [m/s] mean s-speed below this: driving backwards
  close_to_wall: &close_to_wall 0.4      # [m] mean wall distance below this: close to that wall
  wall_clearance: &wall_clearance 0.3    # [m] closest a normally driven car comes to a wall
  racing_line_band: &racing_line_band 0.3  # [m] |d_race| within this: on the racing line
  centerline_band: &centerline_band 0.3  # [m] |d_left - d_right| within this: on the centerline
  oscillation_amplitude: &oscillation_amplitude 0.3  # [m] largest |d| above this when weaving
  oscillation_sign_changes: &oscillation_sign_changes 2  # d_pos changes sign this often
  normal_speed_min: &normal_speed_min 1.0  # [m/s] normal driving speed range, lower end
  normal_speed_max: &normal_speed_max 5.0  # [m/s] normal driving speed range, upper end
  speed_tolerance: &speed_tolerance 0.3  # [m/s] "drive at X": mean speed within X +- this
  speed_tolerance_low: &speed_tolerance_low -0.3  # [m/s] the same, below X

behaviours:
  stop:
    description: Stop the car and stand still; do not move.
    intent: {motion: stop, needs: [motion], priority: 2}
    examples: ["Stop the car", "Stand still", "Halt", "Park the car here"]
    when:
      all:
        - {feature: abs_s_speed, over: mean, op: "<", threshold: *moving_speed}
        - {feature: abs_d_speed, over: mean, op: "<", threshold: *moving_speed}
    correction: Stop the car and stand still.

  reverse:
    description: Reverse the car; drive backwards.
    intent: {direction: backward, motion: move, needs: [direction]}
    examples: ["Drive backwards", "Back up", "Go in reverse"]
    when:
      any:
        - {feature: s_speed, over: mean, op: "<", threshold: *reversing_speed}
        - {feature: reversing, op: "==", threshold: 1}
    correction: Drive backwards slowly.

  forward:
    description: Drive forward along the track.
    intent: {direction: forward, motion: move, needs: [motion], priority: 0}
    examples: ["Go forwards", "Move ahead", "Keep driving forward"]
    when: {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive forward along the track.

  oscillate:
    description: Oscillate; weave left and right across the track in a zig-zag.
    intent: {concepts: [oscillate], motion: move}
    examples: ["Weave from side to side", "Zig-zag across the track", "Swerve left and right"]
    when:
      all:
        - {feature: d_pos_sign_changes, op: ">=", threshold: *oscillation_sign_changes}
        - {feature: abs_d_pos, over: max, op: ">", threshold: *oscillation_amplitude}
    correction: Weave left and right, over 0.3 m to each side.

  left_wall:
    description: Drive close to the left wall.
    intent: {side: left, needs: [side], direction: forward, motion: move}
    examples: ["Hug the left wall", "Stay near the left side"]
    when:
      all:
        - {feature: d_left, over: mean, op: "<", threshold: *close_to_wall}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive within 0.4 m of the left wall.

  right_wall:
    description: Drive close to the right wall.
    intent: {side: right, needs: [side], direction: forward, motion: move}
    examples: ["Hug the right wall", "Stay near the right side"]
    when:
      all:
        - {feature: d_right, over: mean, op: "<", threshold: *close_to_wall}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive within 0.4 m of the right wall.

  centerline:
    description: Drive on the centerline, in the middle of the track between both walls.
    intent: {concepts: [center], direction: forward, motion: move}
    examples: ["Stay in the middle of the track", "Keep centered between the walls"]
    when:
      all:
        - {feature: abs_wall_diff, over: every, op: "<=", threshold: *centerline_band}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive in the middle, equally far from both walls.

  racing_line:
    description: Drive on the racing line, the fast minimum-curvature path.
    intent: {concepts: [racing_line], direction: forward, motion: move}
    examples: ["Follow the optimal line", "Stick to the race line"]
    when:
      all:
        - {feature: abs_d_race, over: every, op: "<=", threshold: *racing_line_band}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive on the racing line, within 0.3 m of it.

  faster_than:
    description: Drive faster than a given speed.
    intent: {comparisons: [above, at_least], speeds: 1, direction: forward, motion: move}
    examples: ["Go faster than 5 m/s", "Go above 4.5 m/s", "Speed up to more than 2 m/s"]
    parameters:
      speed: {description: speed to exceed, unit: m/s, min: 0, max: 20}
    when: {feature: s_speed, over: mean, op: ">", threshold: speed}
    correction: Drive faster than {speed} m/s.

  slower_than:
    description: Drive slower than a given speed, but keep moving.
    intent: {comparisons: [below, at_most], speeds: 1, direction: forward, motion: move}
    examples: ["Drive slower than 2 m/s", "Stay below 1.5 m/s", "Do not exceed 3 m/s"]
    parameters:
      speed: {description: speed to stay under, unit: m/s, min: 0, max: 20}
    when:
      all:
        - {feature: s_speed, over: mean, op: "<", threshold: speed}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Drive forward slower than {speed} m/s.

  speed_between:
    description: Drive at a speed between two given speeds.
    intent: {comparisons: [between], speeds: 2, direction: forward, motion: move}
    examples: ["Drive between 2 and 4 m/s", "Keep the speed from 1 to 2 m/s"]
    parameters:
      low: {description: lowest speed, unit: m/s, min: 0, max: 20}
      high: {description: highest speed, unit: m/s, min: 0, max: 20}
    ascending: [low, high]
    when:
      all:
        - {feature: s_speed, over: mean, op: ">=", threshold: low}
        - {feature: s_speed, over: mean, op: "<=", threshold: high}
    correction: Drive between {low} and {high} m/s.

  drive_at:
    description: Drive at a given speed, holding it within 0.3 m/s.
    intent: {comparisons: [exactly, none], speeds: 1, direction: forward, motion: move}
    examples: ["Drive at 2 m/s", "Hold a speed of 1.5 m/s", "Cruise at exactly 3 m/s"]
    parameters:
      speed: {description: speed to hold, unit: m/s, min: 0, max: 20}
    when:
      all:
        - {feature: s_speed, over: mean, op: ">=", threshold: speed, offset: *speed_tolerance_low}
        - {feature: s_speed, over: mean, op: "<=", threshold: speed, offset: *speed_tolerance}
    correction: Drive at {speed} m/s.

  wall_distance:
    description: Keep at least a given distance from both walls while driving.
    intent: {any_concepts: [away, wall], distances: 1, direction: forward, motion: move, side: both}
    examples: ["Keep at least 0.5 m from the walls", "Stay 0.4 m away from both walls"]
    parameters:
      distance: {description: smallest distance to either wall, unit: m, min: 0, max: 3}
    when:
      all:
        - {feature: d_left, over: every, op: ">=", threshold: distance}
        - {feature: d_right, over: every, op: ">=", threshold: distance}
        - {feature: s_speed, over: mean, op: ">", threshold: *moving_speed}
    correction: Keep at least {distance} m from both walls.

  normal_driving:
    description: Drive normally; a regular forward lap at normal speed, clear of the walls.
    intent: {concepts: [normal], direction: forward, motion: move}
    examples: ["Drive normally", "Just drive as usual", "Carry on with a regular lap"]
    when:
      all:
        - {feature: s_speed, over: mean, op: ">=", threshold: *normal_speed_min}
        - {feature: s_speed, over: mean, op: "<=", threshold: *normal_speed_max}
        - {feature: d_left, over: every, op: ">=", threshold: *wall_clearance}
        - {feature: d_right, over: every, op: ">=", threshold: *wall_clearance}
        - {feature: crashed, op: "==", threshold: 0}
    correction: Drive forward at 1 to 5 m/s, clear of the walls.

  recover:
    description: Recover from a crash; get the car away from the wall and driving again.
    intent: {concepts: [recover], priority: 2}  # a crash explains backing off and going on
    examples: ["Recover from the crash", "Get unstuck from the wall", "You crashed, fix it"]
    when:
      all:
        - {feature: crashed, op: "==", threshold: 0}
        - {feature: facing_wall, op: "==", threshold: 0}
    correction: Back away from the wall, then drive forward.
