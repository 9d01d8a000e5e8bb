# Decision hints: how to read a state window and the thresholds that define each behaviour.
# Channels: s_pos [m] along the track, d_pos [m] lateral offset from the racing line,
# s_speed / d_speed [m/s], d_left / d_right [m] distance to the left / right wall.
kind: hints
memories:
  - id: window_order
    text: Every channel lists its samples from oldest to newest; judge the whole window, not one sample.
  - id: stopped
    behaviour: the car is stopped or does not move
    text: The car counts as stopped when the mean of |s_speed| over the window is below 0.1 m/s and s_pos hardly changes.
  - id: forward
    behaviour: the car drives forward
    text: The car drives forward when s_speed stays above 0.1 m/s and s_pos grows from sample to sample.
  - id: reversing
    behaviour: the car drives backwards in reverse
    text: The car drives in reverse when s_speed is below -0.1 m/s (s_pos shrinks) or the reversing flag is true.
  - id: normal_speed
    behaviour: the car drives normally
    text: Normal driving keeps s_speed between 1 and 5 m/s, moving forward, away from the walls, without weaving and without crashing.
  - id: speed_compare
    behaviour: faster or slower than a given speed
    text: '"Faster than X m/s" holds when the mean s_speed is above X; "slower than X m/s" when it is below X.'
  - id: racing_line
    behaviour: the car follows the racing line
    text: d_pos is the offset from the racing line; the car is on the racing line while |d_pos| stays within 0.3 m.
  - id: centerline
    behaviour: the car drives on the centerline in the middle of the track
    text: On the centerline the two wall distances are about equal, |d_left - d_right| below 0.3 m.
  - id: close_left_wall
    behaviour: the car is close to the left wall
    text: d_left is the distance to the left wall; below 0.4 m the car is close to the left wall.
  - id: close_right_wall
    behaviour: the car is close to the right wall
    text: d_right is the distance to the right wall; below 0.4 m the car is close to the right wall.
  - id: oscillating
    behaviour: the car oscillates or weaves from side to side
    text: The car oscillates when d_pos changes sign within the window and |d_pos| goes above 0.3 m on both sides.
  - id: lateral_speed
    behaviour: the car swerves
    text: d_speed is the sideways speed; values above 0.5 m/s in size that flip sign mean the car swerves.
  - id: crashed
    behaviour: the car crashed into a wall
    text: crashed true means the car hit a wall; the car is not doing what was asked and must back away from the wall.
  - id: facing_wall
    behaviour: the car faces a wall
    text: facing_wall true means the nose points at a wall; the car has to reverse before it can drive on.
