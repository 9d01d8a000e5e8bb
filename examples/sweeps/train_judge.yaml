# policyllm train --task judge --out judge.gguf --top-layers 8 --ray local --workers 2 \
#   --sweep examples/sweeps/train_judge.yaml
# 2 ranks x 2 learning rates x 1 length = 4 trials; the adapter with the lowest dev loss
# (judge: windows of their own simulator seed) is written to --out, every trial to judge.sweep/
rank: [8, 16]
learning_rate: [1.0e-4, 3.0e-4]
epochs: [1.0]                # or steps: [100, 200] (steps override epochs)
dev_windows_per_seed: 20     # judge: dev windows (x 8 instructions = dev examples)
dev_share: 0.2               # compile: share of the examples held out as dev
threads: 1                   # torch threads per trial, whatever the worker count
