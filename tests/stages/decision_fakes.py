"""Test helpers for the decision stage: a word-hashing embedder and window builders."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from policyllm.rag.embedder import Embedder
from policyllm.state import StateWindow


class WordEmbedder(Embedder):
    """Bag-of-words vectors (one hashed dimension per lower-case word): no model needed."""

    model_id = "test-words"

    def __init__(self) -> None:
        super().__init__(use_disk_cache=False)
        self.batches = 0

    def encode_batch(self, texts):
        self.batches += 1
        out = np.zeros((len(texts), 4096), dtype=np.float32)
        for row, text in enumerate(texts):
            for word in "".join(c.lower() if c.isalnum() else " " for c in text).split():
                out[row, int(hashlib.md5(word.encode()).hexdigest(), 16) % 4096] += 1.0
        return out


def window(n: int = 6, reversing: bool = False, crashed: bool = False, **channels) -> StateWindow:
    """Driving forward at 2 m/s in the middle of a 2 m wide track, unless overridden."""
    base = {
        "s_pos": [float(i) for i in range(n)],
        "d_pos": [0.0] * n,
        "s_speed": [2.0] * n,
        "d_speed": [0.0] * n,
        "d_left": [1.0] * n,
        "d_right": [1.0] * n,
    }
    for key, value in channels.items():
        base[key] = value if isinstance(value, list) else [float(value)] * n
    return StateWindow(2.0, base, reversing=reversing, crashed=crashed)


def _answer(props: dict) -> dict:
    return {k: v["const"] if "const" in v else v["enum"][0] for k, v in props.items()}


def first_choice(prompt, constraint) -> str:
    """A scripted reply that picks the first allowed value of every field of the schema."""
    return json.dumps(_answer(constraint.schema["properties"]), separators=(",", ":"))


def choose(behaviour: str):
    """A scripted reply that picks ``behaviour`` and the first number for every parameter."""
    label = behaviour.replace("_", " ")

    def reply(prompt, constraint) -> str:
        props = constraint.schema["properties"]
        allowed = props["behaviour"].get("enum") or [props["behaviour"]["const"]]
        assert label in allowed, allowed
        answer = _answer(props)
        answer["behaviour"] = label
        return json.dumps(answer, separators=(",", ":"))
    return reply


def without_intents(profile):
    """The profile with every behaviour's slot intent removed: compiling then goes through
    retrieval and the model's choice (the path of libraries that declare no intents)."""
    behaviours = {name: spec.model_copy(update={"intent": None})
                  for name, spec in profile.behaviours.items()}
    return profile.model_copy(update={"behaviours": behaviours})
