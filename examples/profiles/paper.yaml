# The paper's benchmark semantics: the built-in library with the paper's published check
# definitions for its eight instructions (policyllm/profiles/behaviours_paper.yaml).
name: paper
description: behaviours defined as the reference paper's published checks
parameters: builtin:parameters
behaviours: builtin:behaviours_paper
decision: {mode: compiled, period_s: 2.0}
tuner: {form: levels, top_k: 3}
