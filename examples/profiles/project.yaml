# The project's own, stricter semantics for the paper's eight benchmark behaviours: the
# built-in library with policyllm/profiles/behaviours_project.yaml (`--checks project` measures
# them). The default profile's library follows the paper's published check definitions.
name: project
description: behaviours defined by the project's own, stricter checks
parameters: builtin:parameters
behaviours: builtin:behaviours_project
decision: {mode: compiled, period_s: 2.0}
tuner: {form: levels, top_k: 3}
