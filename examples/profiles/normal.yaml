# Everyday driving: the built-in parameter space and behaviour library, compiled decisions.
name: normal
description: everyday driving on the built-in tracks
parameters: builtin:parameters
behaviours: builtin:behaviours
decision: {mode: compiled, period_s: 2.0}
tuner: {form: levels, top_k: 3}
