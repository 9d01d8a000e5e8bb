"""A few LoRA steps on tiny data with the built-in model: the loss drops, the exported adapter
loads in llama.cpp and changes its outputs the way it changes the torch model's. (The merge is
checked on a tiny GGUF in test_data_export.py: merging the whole model here cost minutes.)"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("peft")
pytest.importorskip("gguf")

from policyllm.llm.types import ChatMessage  # noqa: E402
from policyllm.train.data import TrainExample, decision_answer  # noqa: E402

pytestmark = pytest.mark.slow

QUESTIONS = [("Is the car standing still? It moves at 2 m/s.", False),
             ("Is the car standing still? It moves at 0 m/s.", True),
             ("Does the car reverse? Its speed is -1 m/s.", True),
             ("Does the car reverse? Its speed is 3 m/s.", False)]


def _examples() -> list[TrainExample]:
    return [TrainExample("judge", (ChatMessage("user", q),), decision_answer(label, "Stop now"),
                         {}) for q, label in QUESTIONS]


def _logits(model_path: str, adapter: str | None, tokens: list[int]) -> np.ndarray:
    import llama_cpp

    from policyllm.llm.llamacpp import LlamaCppBackend

    backend = LlamaCppBackend(model_path, n_ctx=512, threads=2, adapter=adapter)
    llm = backend._loaded.llm
    with backend._loaded.lock:
        llm.reset()
        llm.eval(tokens)
        out = np.ctypeslib.as_array(llama_cpp.llama_get_logits_ith(llm._ctx.ctx, -1),
                                    shape=(llm.n_vocab(),)).copy()
        llm.reset()
    return out


def test_tiny_training_exports_an_adapter_llama_cpp_applies(tmp_path) -> None:
    import torch

    from policyllm.spec import default_profile
    from policyllm.train.lora import Recipe
    from policyllm.train.run import run_training

    recipe = Recipe(task="judge", seed=0, rank=4, alpha=8.0, learning_rate=5e-3,
                    warmup_steps=1, batch_size=4, steps=6, top_layers=3)
    out = tmp_path / "tiny.gguf"
    run = run_training(default_profile(), out, recipe, examples=_examples(),
                       checkpoint_dir=tmp_path / "ckpt")
    losses = run.result.losses
    assert len(losses) == 6 and losses[-1] < 0.7 * losses[0], losses
    assert run.adapter_bytes == out.stat().st_size > 0
    assert run.loss_png is not None and run.loss_png.stat().st_size > 0
    assert (tmp_path / "ckpt" / "checkpoint.pt").is_file()

    from policyllm.train.export import read_recipe

    stored = read_recipe(out)
    assert stored is not None and stored["rank"] == 4 and stored["steps"] == 6

    # llama.cpp with the adapter moves the logits as the trained torch model moves them
    base = run.loaded
    tokens = base.prompt_ids([ChatMessage("user", QUESTIONS[0][0])]) + \
        base.answer_ids('{"adhering":')[:-1]
    model_path = str(base.gguf_path)
    plain = _logits(model_path, None, tokens)
    tuned = _logits(model_path, str(out), tokens)
    with torch.no_grad():
        ids = torch.tensor([tokens])
        torch_tuned = run.model(ids).logits[0, -1].numpy()
        with run.model.disable_adapter():
            torch_plain = run.model(ids).logits[0, -1].numpy()
    delta_cpp, delta_torch = tuned - plain, torch_tuned - torch_plain
    assert np.linalg.norm(delta_cpp) > 0.2 * np.linalg.norm(plain - plain.mean())
    assert np.corrcoef(delta_cpp, delta_torch)[0, 1] > 0.9
