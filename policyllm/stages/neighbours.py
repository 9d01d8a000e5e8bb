"""Nearest labelled wordings: a behaviour for an instruction whose words the grammar lacks.

When no behaviour's slots fit an instruction, the instruction may still say a known behaviour
in words the grammar has no slot for ("follow the optimised line"). :class:`WordingNeighbours`
holds labelled reference texts: the library's descriptions and examples, and the *train*
split's generated wordings, each labelled with its behaviour, or with ``None`` for the
wordings no behaviour fits. A behaviour is proposed only when every check agrees:

1. the whole instruction's nearest label is the behaviour, with cosine similarity at least
   ``min_similarity`` and ahead of the next label (``None`` included) by ``min_margin``;
2. the instruction's *informative* unread words (words the grammar did not read that occur in
   the reference texts of fewer than ``max_spread`` labels; "track" or "move" occur under
   almost every label and tell nothing) retrieve the same behaviour on their own, with
   similarity at least ``min_word_similarity``: the words the grammar lacks must carry the
   meaning, not the shared frame ("... along the track");
3. the behaviour's intent needs no implied slot (``needs``: direction, side or motion):
   retrieval may supply a missing concept ("optimised line" for the racing line), never a
   direction, side or motion, which only the slots decide;
4. the slots do not contradict it (direction, side, motion), they hold exactly the speeds and
   distances its intent asks for, and a comparison they state is one the intent allows.

The thresholds were calibrated on the train split (each wording's own family left out of the
references: 32 right binds, 0 wrong) and the dev split (14 right, 0 wrong). On the fresh
held-out families (``FRESH_FAMILIES``, measured once after) the rule made 12 right binds and
5 wrong ones, 4 of them of wordings no behaviour fits ("record a video of the lap" took
normal driving from "lap"; "drive a wavy line" the racing line from "line"): a word that
occurs under one or two labels can still be the shared frame, not the meaning. A wrong bind
is worse than an unmatched outcome, so the decision stage does not consult the neighbours
unless it is given them (``DecisionStage(..., neighbours=True)``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..behaviours import BehaviourSpec
from .compile import contradiction
from .instruction import Slots
from .wording_text import content_words

__all__ = ["NeighbourMatch", "WordingNeighbours", "NEIGHBOURS_VERSION", "train_references"]

NEIGHBOURS_VERSION = "neighbours-1"  # part of the spec cache key: change it with the rule
MIN_SIMILARITY = 0.65  # cosine similarity of the whole instruction to the nearest reference
MIN_MARGIN = 0.03  # lead of the nearest label over the next one (unmatched included)
MIN_WORD_SIMILARITY = 0.3  # similarity of the informative unread words alone
MAX_SPREAD = 3  # a word under this many labels or more says nothing about the behaviour


@dataclass(frozen=True)
class NeighbourMatch:
    """A behaviour the neighbours propose, with the evidence."""

    behaviour: str
    similarity: float  # whole instruction, nearest reference of the behaviour
    margin: float  # over the next label
    words: str  # the informative unread words
    word_similarity: float

    def note(self) -> str:
        return (f"no behaviour's slots fit; nearest labelled wordings say {self.behaviour} "
                f"({self.similarity:.2f}, +{self.margin:.2f}; unread words {self.words!r}: "
                f"{self.word_similarity:.2f})")


def train_references(library: Mapping[str, BehaviourSpec]) -> list[tuple[str, str | None]]:
    """(text, label) of the train split's wordings whose behaviour is in the library or None."""
    from ..wordings import generate_wordings

    return [(w.text, w.behaviour) for w in generate_wordings(splits=("train",))
            if w.behaviour is None or w.behaviour in library]


class WordingNeighbours:
    """Labelled reference texts and the acceptance rule of the module docstring."""

    def __init__(self, library: Mapping[str, BehaviourSpec], embedder: object,
                 references: Iterable[tuple[str, str | None]] = (), *,
                 min_similarity: float = MIN_SIMILARITY, min_margin: float = MIN_MARGIN,
                 min_word_similarity: float = MIN_WORD_SIMILARITY,
                 max_spread: int = MAX_SPREAD) -> None:
        self.library = dict(library)
        self.embedder = embedder
        pairs: list[tuple[str, str | None]] = [
            (text, name) for name, spec in self.library.items()
            for text in (spec.description, *spec.examples)]
        pairs.extend(references)
        self.texts = [t for t, _ in pairs]
        self.labels: list[str | None] = [label for _, label in pairs]
        self.min_similarity = min_similarity
        self.min_margin = min_margin
        self.min_word_similarity = min_word_similarity
        self.max_spread = max_spread
        spread: dict[str, set[str | None]] = {}
        for text, label in pairs:
            for word in content_words(text):
                spread.setdefault(word, set()).add(label)
        self._spread = {w: len(labels) for w, labels in spread.items()}
        self._matrix: np.ndarray | None = None

    def _vectors(self) -> np.ndarray:
        if self._matrix is None:
            self._matrix = self.embedder.embed(self.texts)  # type: ignore[attr-defined]
        return self._matrix

    def ranked(self, text: str) -> list[tuple[str | None, float]]:
        """Every label with its best cosine similarity to ``text``, best first."""
        query = self.embedder.embed_query(text)  # type: ignore[attr-defined]
        scores = self._vectors() @ np.asarray(query, dtype=np.float32)
        best: dict[str | None, float] = {}
        for label, score in zip(self.labels, scores.tolist(), strict=True):
            if score > best.get(label, -np.inf):
                best[label] = float(score)
        return sorted(best.items(), key=lambda kv: -kv[1])

    def informative(self, words: Sequence[str]) -> list[str]:
        """The words that occur under fewer than ``max_spread`` labels (or under none)."""
        return [w for w in words if self._spread.get(w, 0) < self.max_spread]

    def consistent(self, name: str, slots: Slots) -> bool:
        """Check 3 and 4 of the module docstring for one behaviour."""
        intent = self.library[name].intent
        if intent is None or intent.needs:
            return False
        if contradiction(intent, slots) is not None:
            return False
        if len(slots.speeds_mps) != intent.speeds or len(slots.distances_m) != intent.distances:
            return False
        return not (intent.comparisons and slots.comparison is not None
                    and slots.comparison not in intent.comparisons)

    def match(self, instruction: str, slots: Slots) -> NeighbourMatch | None:
        """The behaviour every check agrees on (None: leave the instruction unmatched)."""
        words = " ".join(self.informative(slots.unread))
        if not words:
            return None
        ranked = self.ranked(instruction)
        name, similarity = ranked[0]
        if name is None or similarity < self.min_similarity:
            return None
        margin = similarity - (ranked[1][1] if len(ranked) > 1 else 0.0)
        if margin < self.min_margin or not self.consistent(name, slots):
            return None
        by_words = self.ranked(words)
        if by_words[0][0] != name or by_words[0][1] < self.min_word_similarity:
            return None
        return NeighbourMatch(name, round(similarity, 4), round(margin, 4), words,
                              round(by_words[0][1], 4))
