# policyllm sweep examples/sweeps/two_models.yaml --ray local --workers 2 --out sweep-results
# 2 models x 3 built-in tracks x 20 control instructions x 1 seed = 120 control episodes.
name: two_models
evaluation: control          # one episode = one instruction of `eval control`
profiles: [null]             # null: the built-in default profile; or paths to profile YAMLs
models:
  - {label: smollm2-q4_1, backend: llamacpp, model: builtin}
  # a fixed reply (the same proposal for every instruction): the no-understanding reference
  - {label: fixed-reply, backend: scripted, model: scripted_reply.json}
tracks: [oval, twisty, hairpin]
instructions: all            # or ids such as [E_C/0, E_V/2, E_R/4]
seeds: [0]
form: numeric
top_k: 3                     # retrieved memories (0: no RAG)
seconds: 15.0                # simulated seconds per closed-loop run
