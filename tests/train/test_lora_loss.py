"""The training loss: answer tokens only, the judge's decision token found and weighted, its
loss and accuracy tracked (a tiny random Llama, no model file)."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from policyllm.train.base import BaseModel  # noqa: E402
from policyllm.train.data import decision_answer  # noqa: E402
from policyllm.train.lora import _answer_loss, _batch, key_positions  # noqa: E402

EOS = 1


class FakeCharTokenizer:
    """A fake tokenizer for the tests: one token per character."""

    def __call__(self, text: str, add_special_tokens: bool = False) -> dict[str, list[int]]:
        return {"input_ids": [2 + (ord(c) % 60) for c in text]}


class Wrapped:
    """Stands in for the peft wrapper: ``get_base_model`` returns the causal LM."""

    def __init__(self, model) -> None:
        self.model = model

    def get_base_model(self):
        return self.model


def _base() -> BaseModel:
    return BaseModel(model=None, arch="llama", source="fake", gguf_path=None, eos_id=EOS,
                     _tokenizer=FakeCharTokenizer())


def _encoded(base: BaseModel, adhering: bool, prompt_len: int = 5) -> tuple[list[int], int]:
    prompt = [3 + i for i in range(prompt_len)]
    return prompt + base.answer_ids(decision_answer(adhering, "Stop now")), prompt_len


def test_key_positions_point_at_the_decision_token() -> None:
    base = _base()
    encoded = [_encoded(base, True), _encoded(base, False, prompt_len=9)]
    keys = key_positions(base, "judge", encoded)
    prefix = len('{"adhering":')
    assert keys == [5 + prefix, 9 + prefix]
    tokenizer = FakeCharTokenizer()
    assert encoded[0][0][keys[0]] == tokenizer("t")["input_ids"][0]  # true
    assert encoded[1][0][keys[1]] == tokenizer("f")["input_ids"][0]  # false
    assert key_positions(base, "tune", encoded) == [None, None]
    bad = [([3, 4, 5] + base.answer_ids('{"choice":1}'), 3)]
    assert key_positions(base, "judge", bad) == [None]


def _tiny_model():
    config = transformers.LlamaConfig(vocab_size=64, hidden_size=16, intermediate_size=32,
                                      num_hidden_layers=1, num_attention_heads=2,
                                      num_key_value_heads=2, max_position_embeddings=128)
    torch.manual_seed(0)
    return transformers.LlamaForCausalLM(config).eval()


def _token_losses(model, ids: list[int]) -> torch.Tensor:
    with torch.no_grad():
        logits = model(input_ids=torch.tensor([ids])).logits[0, :-1]
    return torch.nn.functional.cross_entropy(logits, torch.tensor(ids[1:]), reduction="none")


def test_the_decision_token_is_weighted_and_tracked() -> None:
    base, model = _base(), _tiny_model()
    items = [_encoded(base, True), _encoded(base, False, prompt_len=7)]
    keys = key_positions(base, "judge", items)
    per_token = [_token_losses(model, ids) for ids, _ in items]
    answer = torch.cat([t[start - 1:] for t, (_, start) in zip(per_token, items, strict=True)])
    key = torch.stack([t[k - 1] for t, k in zip(per_token, keys, strict=True)])
    with torch.no_grad():
        plain, key_loss, key_right = _answer_loss(Wrapped(model), _batch(items, EOS, keys, 1.0))
        heavy, key_loss_10, _ = _answer_loss(Wrapped(model), _batch(items, EOS, keys, 10.0))
        none, no_key, no_right = _answer_loss(Wrapped(model), _batch(items, EOS))
    assert float(plain) == pytest.approx(float(answer.mean()), rel=1e-5)  # prompt unscored
    assert float(none) == pytest.approx(float(plain), rel=1e-6)
    want = (answer.sum() + 9.0 * key.sum()) / (len(answer) + 9.0 * len(key))
    assert float(heavy) == pytest.approx(float(want), rel=1e-5)
    assert key_loss == pytest.approx(float(key.mean()), rel=1e-5) == key_loss_10
    assert 0.0 <= key_right <= 1.0
    assert math.isnan(no_key) and math.isnan(no_right)


def test_batches_hold_both_decisions_even_when_length_tells_them_apart() -> None:
    from policyllm.train.lora import _order

    classes = [i % 2 for i in range(64)]  # 1: "not adhering", its answer 10 tokens longer
    lengths = [300 + (i * 7) % 13 + 10 * classes[i] for i in range(64)]
    mixed = _order(64, 8, 8, seed=2, lengths=lengths, classes=classes)
    assert all(sum(classes[i] for i in batch) == 4 for batch in mixed)
    assert sorted(i for batch in mixed for i in batch) == list(range(64))  # one epoch
    assert mixed == _order(64, 8, 8, seed=2, lengths=lengths, classes=classes)
    by_length = _order(64, 8, 8, seed=2, lengths=lengths)  # what sorting alone does
    assert any(sum(classes[i] for i in batch) in (0, 8) for batch in by_length)
    uneven = [int(i < 16) for i in range(64)]  # a quarter of one class: 2 per batch
    assert all(sum(uneven[i] for i in batch) == 2
               for batch in _order(64, 8, 8, seed=0, lengths=lengths, classes=uneven))
