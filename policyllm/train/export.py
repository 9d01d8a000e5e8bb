"""Write a trained LoRA as a llama.cpp adapter GGUF, or merged into an f16 model GGUF.

Both use the ``gguf`` package: its tensor-name map turns Hugging Face names into llama.cpp's
(``model.layers.3.self_attn.q_proj`` -> ``blk.3.attn_q``), ``GGUFWriter`` writes the file and
``GGUFReader`` + ``quants.dequantize`` read the base for a merge. What llama.cpp's own
``convert_lora_to_gguf.py`` does beyond that, done here too:

- adapter metadata ``general.type = adapter``, ``adapter.type = lora``, ``adapter.lora.alpha``;
- tensors ``<base name>.lora_a`` ([rank, in]) and ``.lora_b`` ([out, rank]);
- llama's q and k rows are stored permuted for llama.cpp's rotary layout (transformers undoes
  that permutation when it loads a GGUF), so ``lora_b`` of q and k gets the same permutation.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["lora_tensors", "write_adapter_gguf", "write_merged_gguf", "read_recipe",
           "RECIPE_KEY"]

RECIPE_KEY = "policyllm.recipe"
_LORA_KEY = re.compile(r"^(?:base_model\.model\.)?(?P<module>.+)\.lora_(?P<ab>[AB])\.weight$")


def _permute_rows(weights: np.ndarray, n_head: int, n_head_kv: int | None) -> np.ndarray:
    """llama.cpp's rotary row order (the permutation of convert_hf_to_gguf's LlamaModel)."""
    if n_head_kv is not None and n_head != n_head_kv:
        n_head = n_head_kv
    shape = weights.shape
    return (weights.reshape(n_head, 2, shape[0] // n_head // 2, *shape[1:])
            .swapaxes(1, 2).reshape(shape))


def lora_tensors(state: Mapping[str, Any], arch: str, config: Mapping[str, Any]
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """llama.cpp base tensor name -> (A [rank, in], B [out, rank]) as float32 arrays."""
    import gguf

    try:
        gguf_arch = next(a for a, name in gguf.MODEL_ARCH_NAMES.items() if name == arch)
    except StopIteration:
        raise ValueError(f"the gguf package has no architecture {arch!r}") from None
    blocks = int(config["num_hidden_layers"])
    names = gguf.get_tensor_name_map(gguf_arch, blocks)
    pairs: dict[str, dict[str, np.ndarray]] = {}
    for key, tensor in state.items():
        match = _LORA_KEY.match(key)
        if match is None:
            continue
        module = match["module"]
        target = names.get_name(module + ".weight", try_suffixes=(".weight",))
        if target is None:
            raise ValueError(f"no llama.cpp tensor name for {module!r}")
        pairs.setdefault(target, {})[match["ab"]] = tensor.detach().float().cpu().numpy()
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    heads = int(config["num_attention_heads"])
    kv_heads = int(config.get("num_key_value_heads") or heads)
    for target, ab in pairs.items():
        if set(ab) != {"A", "B"}:
            raise ValueError(f"LoRA of {target} lacks its A or B matrix")
        b = ab["B"]
        if arch == "llama" and ".attn_q." in target:
            b = _permute_rows(b, heads, heads)
        elif arch == "llama" and ".attn_k." in target:
            b = _permute_rows(b, heads, kv_heads)
        out[target] = (ab["A"], b)
    if not out:
        raise ValueError("the state holds no LoRA tensors")
    return out


def _gguf_arch_name(arch: str) -> str:
    return arch  # transformers' llama/qwen2/... are also llama.cpp's architecture names


def write_adapter_gguf(path: Path, tensors: Mapping[str, tuple[np.ndarray, np.ndarray]],
                       arch: str, alpha: float, recipe: Mapping[str, Any],
                       dtype: str = "f16") -> int:
    """Write the adapter GGUF; returns its size in bytes."""
    import gguf

    np_dtype = np.float16 if dtype == "f16" else np.float32
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = gguf.GGUFWriter(str(path), _gguf_arch_name(arch))
    writer.add_string("general.type", "adapter")
    writer.add_string("general.name", f"policyllm {recipe.get('task', '')} LoRA")
    writer.add_string("adapter.type", "lora")
    writer.add_float32("adapter.lora.alpha", float(alpha))
    writer.add_string(RECIPE_KEY, json.dumps(dict(recipe), sort_keys=True))
    for name, (a, b) in sorted(tensors.items()):
        writer.add_tensor(f"{name}.lora_a", a.astype(np_dtype))
        writer.add_tensor(f"{name}.lora_b", b.astype(np_dtype))
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    return path.stat().st_size


def read_recipe(path: Path) -> dict[str, Any] | None:
    """The recipe stored in an adapter GGUF (None when it has none)."""
    import gguf

    field = gguf.GGUFReader(str(path)).fields.get(RECIPE_KEY)
    return None if field is None else json.loads(str(field.contents()))


def write_merged_gguf(base_path: Path, out_path: Path,
                      tensors: Mapping[str, tuple[np.ndarray, np.ndarray]], scale: float,
                      recipe: Mapping[str, Any]) -> int:
    """The base GGUF with ``scale * B @ A`` added to its LoRA'd weights, every matrix in f16
    (vectors stay f32), metadata copied; returns the size in bytes."""
    import gguf

    reader = gguf.GGUFReader(str(base_path))
    arch = str(reader.fields["general.architecture"].contents())
    writer = gguf.GGUFWriter(str(out_path), arch)
    for key, field in reader.fields.items():
        if key.startswith("GGUF.") or key == "general.architecture":
            continue
        if key == "general.file_type":
            writer.add_uint32(key, int(gguf.LlamaFileType.MOSTLY_F16))
            continue
        sub_type = field.types[1] if field.types[0] == gguf.GGUFValueType.ARRAY else None
        writer.add_key_value(key, field.contents(), field.types[0], sub_type=sub_type)
    writer.add_string(RECIPE_KEY, json.dumps(dict(recipe), sort_keys=True))
    unused = set(tensors)
    for tensor in reader.tensors:
        values = gguf.quants.dequantize(tensor.data, tensor.tensor_type).astype(np.float32)
        if tensor.name in tensors:
            a, b = tensors[tensor.name]
            values = values + scale * (b @ a)
            unused.discard(tensor.name)
        kept = values.astype(np.float16) if values.ndim >= 2 else values
        writer.add_tensor(tensor.name, kept)
    if unused:
        raise ValueError(f"LoRA tensors without a base tensor: {sorted(unused)[:3]}")
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    return out_path.stat().st_size
