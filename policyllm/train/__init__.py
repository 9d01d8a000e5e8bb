"""Fine-tuning the deployed model: training data, LoRA, GGUF export, quantization."""
