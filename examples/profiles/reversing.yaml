# Reversing allowed: the built-in space already lets v_min / v_max go negative; this profile
# starts with reversing-friendly limits and checks more often so a "back up" request acts quickly.
name: reversing
description: manoeuvring profile in which the tuner may make the car drive backwards
behaviours: builtin:behaviours
parameters: builtin:parameters
decision: {mode: compiled, period_s: 1.0, window_s: 1.5, samples: 8}
tuner: {form: levels, top_k: 4}
