# The built-in default profile: the default parameter space, the MPC at N = 40 / 20 Hz,
# compiled decisions every 2 s and level-based tuner proposals from the built-in model.
name: default
description: everyday driving of a 1:10 car on the built-in tracks
parameters: parameters.yaml
behaviours: behaviours.yaml
mpc:
  horizon: 40
  dt_s: 0.05
  rate_hz: 20
  solver: rti
decision:
  mode: compiled
  period_s: 2.0
  window_s: 2.0
  samples: 10
  rag: true
  top_k: 3
tuner:
  form: levels
  top_k: 3
backend:
  kind: llamacpp
  model: builtin
sim:
  model: single_track   # the simulated car: single_track (dynamic, F1TENTH-gym) or kinematic
  tyres: linear
  delay_s: 0.02
