"""Hypothesis strategies shared by the reliability fuzz tests (random and near-valid inputs)."""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from policyllm.resources import builtin_profile_dir

# examples per fuzz test: small for CI, raise with POLICYLLM_FUZZ_EXAMPLES for a long hunt
FUZZ_EXAMPLES = int(os.environ.get("POLICYLLM_FUZZ_EXAMPLES", "25"))
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# numbers a hand-edited or corrupted file may hold: huge, tiny, negative, NaN, inf
EXTREME_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-320, math.nan, math.inf, -math.inf]),
)
HUGE_INTS = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([10**400, -(10**400), 2**63, -(2**63) - 1]),
)
WEIRD_TEXT = st.one_of(
    st.text(max_size=30),
    st.sampled_from([
        "", " ", "\x00", "~nobody_here/x.yaml", "builtin:", "builtin:../../etc/passwd",
        "builtin:nonexistent", "/", ".", "..", "a" * 300, "日本語", "\u202e", "nan", "1e999",
        "v_min + 0.5 <= v_max", "v_min * v_max <= 1", "1" * 400 + " * v_min <= 1",
        "v_min <= " + "1" * 400, "v_min + " * 3000 + "v_max <= 1", "__import__('os')",
        "v_min < v_max < 3", "(v_min <= v_max) <= 1",
    ]),
)
SCALARS = st.one_of(st.none(), st.booleans(), HUGE_INTS, EXTREME_FLOATS, WEIRD_TEXT)


def random_values(max_leaves: int = 12) -> st.SearchStrategy[Any]:
    """Arbitrary nested YAML-able data (mappings with text or number keys, lists, scalars)."""
    keys = st.one_of(st.text(max_size=12), st.integers(-5, 5), st.booleans(), st.none())
    return st.recursive(
        SCALARS,
        lambda children: st.one_of(
            st.lists(children, max_size=4),
            st.dictionaries(keys, children, max_size=4),
        ),
        max_leaves=max_leaves,
    )


def default_profile_data() -> dict[str, Any]:
    """The built-in default profile as one plain mapping, its referenced files inlined."""
    folder = builtin_profile_dir()
    data = yaml.safe_load((folder / "default.yaml").read_text(encoding="utf-8"))
    data["parameters"] = yaml.safe_load((folder / "parameters.yaml").read_text(encoding="utf-8"))
    behaviours = data.get("behaviours")
    if isinstance(behaviours, str):
        library = yaml.safe_load((folder / behaviours).read_text(encoding="utf-8"))
        data["behaviours"] = library["behaviours"]
    return data


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for key, value in node.items():
            out += _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            out += _paths(value, (*prefix, index))
    return out


def _parent(root: Any, path: tuple[Any, ...]) -> Any:
    node = root
    for key in path[:-1]:
        node = node[key]
    return node


@st.composite
def mutated(draw: st.DrawFn, base: dict[str, Any], max_mutations: int = 3) -> Any:
    """``base`` with a few random edits: a value replaced (wrong type, extreme number, unicode,
    random structure), a key deleted, an unknown key added, or the top replaced."""
    data: Any = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, max_mutations))):
        paths = _paths(data)
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "delete", "add", "top"]))
        if action == "top" or not path:
            if draw(st.booleans()):
                data = draw(random_values())
                break
            path = path or ()
        if not path:
            continue
        parent = _parent(data, path)
        key = path[-1]
        if action == "replace" or action == "top":
            parent[key] = draw(st.one_of(SCALARS, random_values(6)))
        elif action == "delete":
            del parent[key]
        elif isinstance(parent, dict):
            parent[draw(st.one_of(st.text(max_size=10), st.integers()))] = draw(SCALARS)
        else:
            parent.append(draw(random_values(4)))
    return data


def dump_yaml(data: Any) -> str:
    """YAML text of arbitrary data (falls back to repr-ish text for what YAML cannot dump)."""
    try:
        return yaml.safe_dump(data, allow_unicode=True, sort_keys=False)
    except (yaml.YAMLError, ValueError, TypeError, RecursionError):
        return str(data)


def write(tmp: Path, name: str, text: str | bytes) -> Path:
    path = tmp / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
    return path
