"""Fast tests of the training data, batching and the GGUF tensor map (no model loaded)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policyllm.llm import Decision, load_grammar
from policyllm.train.data import decision_answer
from policyllm.train.export import _permute_rows, lora_tensors
from policyllm.train.lora import _order

pytest.importorskip("gguf")


@pytest.mark.parametrize("adhering", [True, False])
@pytest.mark.parametrize("instruction", ["Don't move", "Oscillate!", "a", 'say "hi" \\ now' * 9])
def test_decision_answer_is_what_the_grammar_writes(adhering: bool, instruction: str) -> None:
    text = decision_answer(adhering, instruction)
    decision = Decision.model_validate_json(text)
    assert decision.adhering is adhering
    assert decision.action == ("continue" if adhering else "change")
    if adhering:
        assert text == '{"adhering":true,"action":"continue","instruction":""}'
    else:
        assert 4 <= len(decision.instruction) <= 64
        assert '"' not in decision.instruction and "\\" not in decision.instruction
    assert load_grammar("decision").lark  # the grammar the answers follow exists


def test_rotary_permutation_undoes_the_one_transformers_applies() -> None:
    transformers = pytest.importorskip("transformers.modeling_gguf_pytorch_utils")
    processor = transformers.LlamaTensorProcessor(
        config={"num_attention_heads": 9, "num_key_value_heads": 3})
    rng = np.random.default_rng(0)
    for rows, kv in ((576, 9), (192, 3)):
        gguf_rows = rng.normal(size=(rows, 8)).astype(np.float32)
        hf_rows = processor._reverse_permute_weights(gguf_rows, 9, kv)
        assert not np.array_equal(hf_rows, gguf_rows)
        np.testing.assert_array_equal(_permute_rows(hf_rows, 9, kv), gguf_rows)


def test_lora_tensors_map_names_and_permute_only_q_and_k() -> None:
    torch = pytest.importorskip("torch")
    config = {"num_hidden_layers": 2, "num_attention_heads": 9, "num_key_value_heads": 3}
    gen = torch.Generator().manual_seed(0)
    state = {}
    for module, out in (("self_attn.q_proj", 576), ("self_attn.k_proj", 192),
                        ("self_attn.v_proj", 192), ("mlp.down_proj", 576)):
        prefix = f"base_model.model.model.layers.1.{module}"
        state[f"{prefix}.lora_A.weight"] = torch.randn(4, 64, generator=gen)
        state[f"{prefix}.lora_B.weight"] = torch.randn(out, 4, generator=gen)
    tensors = lora_tensors(state, "llama", config)
    assert sorted(tensors) == ["blk.1.attn_k.weight", "blk.1.attn_q.weight",
                               "blk.1.attn_v.weight", "blk.1.ffn_down.weight"]
    b_v = state["base_model.model.model.layers.1.self_attn.v_proj.lora_B.weight"].numpy()
    np.testing.assert_array_equal(tensors["blk.1.attn_v.weight"][1], b_v)
    b_q = state["base_model.model.model.layers.1.self_attn.q_proj.lora_B.weight"].numpy()
    np.testing.assert_array_equal(tensors["blk.1.attn_q.weight"][1], _permute_rows(b_q, 9, 9))
    with pytest.raises(ValueError, match="lacks"):
        lora_tensors({k: v for k, v in state.items() if "k_proj.lora_B" not in k}, "llama",
                     config)


def test_batches_are_seeded_and_cover_every_example_each_epoch() -> None:
    lengths = [int(v) for v in np.random.default_rng(1).integers(10, 400, 37)]
    a = _order(37, 8, 4, seed=3, lengths=lengths)
    assert a == _order(37, 8, 4, seed=3, lengths=lengths)
    assert a != _order(37, 8, 4, seed=4, lengths=lengths)
    assert len(a) == 8 and all(len(b) == 4 for b in a)
    assert len({i for b in a[:9] for i in b}) == 32  # one epoch: no repeats
    assert json.dumps(a)  # plain ints


def test_quantize_rejects_unknown_types(tmp_path) -> None:
    from policyllm.train.quantize import quantize_gguf

    with pytest.raises(ValueError, match="unknown quant type"):
        quantize_gguf(tmp_path / "a.gguf", tmp_path / "b.gguf", "Q3_XYZ")
    with pytest.raises(FileNotFoundError):
        quantize_gguf(tmp_path / "missing.gguf", tmp_path / "b.gguf", "Q8_0")


def test_merge_adds_scaled_lora_to_a_quantized_base(tmp_path) -> None:
    """write_merged_gguf on a tiny GGUF (one Q8_0 matrix, one f32 vector): the merged f16
    matrix is the dequantized base plus scale * B @ A, metadata and vectors are kept."""
    import gguf

    from policyllm.train.export import read_recipe, write_merged_gguf

    rng = np.random.default_rng(0)
    weight = rng.normal(size=(8, 64)).astype(np.float32)  # [out, in]
    norm = rng.normal(size=64).astype(np.float32)
    base = tmp_path / "base.gguf"
    writer = gguf.GGUFWriter(str(base), "llama")
    writer.add_uint32("llama.block_count", 1)
    q8 = gguf.quants.quantize(weight, gguf.GGMLQuantizationType.Q8_0)
    writer.add_tensor("blk.0.attn_q.weight", q8, raw_shape=q8.shape,
                      raw_dtype=gguf.GGMLQuantizationType.Q8_0)
    writer.add_tensor("blk.0.attn_norm.weight", norm)
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    a = rng.normal(size=(2, 64)).astype(np.float32)
    b = rng.normal(size=(8, 2)).astype(np.float32)
    out = tmp_path / "merged.gguf"
    size = write_merged_gguf(base, out, {"blk.0.attn_q.weight": (a, b)}, 0.5, {"rank": 2})
    assert size == out.stat().st_size
    reader = gguf.GGUFReader(str(out))
    tensors = {t.name: t for t in reader.tensors}
    merged = np.asarray(tensors["blk.0.attn_q.weight"].data, dtype=np.float32)
    dequantized = gguf.quants.dequantize(q8, gguf.GGMLQuantizationType.Q8_0)
    np.testing.assert_allclose(merged, dequantized + 0.5 * b @ a, rtol=2e-3, atol=2e-3)
    np.testing.assert_array_equal(tensors["blk.0.attn_norm.weight"].data, norm)
    assert int(reader.fields["llama.block_count"].contents()) == 1
    assert read_recipe(out) == {"rank": 2}
    with pytest.raises(ValueError, match="without a base tensor"):
        write_merged_gguf(base, tmp_path / "bad.gguf", {"blk.9.attn_q.weight": (a, b)}, 1.0, {})
