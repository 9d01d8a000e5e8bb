"""The labelled-wordings fallback: a behaviour only when every check agrees (no model)."""

from __future__ import annotations

import pytest
from decision_fakes import WordEmbedder

from policyllm.spec import default_profile
from policyllm.stages.decision import DecisionStage
from policyllm.stages.instruction import parse_slots
from policyllm.stages.neighbours import WordingNeighbours

# a tiny reference set in our own words; the bag-of-words embedder makes similarities exact
REFERENCES = [
    ("glide along the curly ribbon", "oscillate"),
    ("curly ribbon please", "oscillate"),
    ("glide with the tail leading", "reverse"),
    ("tail leading", "reverse"),
    ("glide and sing a merry ribbon song", None),
    ("merry song", None),
]


@pytest.fixture()
def neighbours() -> WordingNeighbours:
    library = default_profile().behaviours
    return WordingNeighbours(library, WordEmbedder(), REFERENCES, min_similarity=0.5,
                             min_margin=0.03, min_word_similarity=0.3, max_spread=3)


def test_a_concept_behaviour_is_found_by_its_unread_words(neighbours) -> None:
    text = "glide along the curly ribbon"
    found = neighbours.match(text, parse_slots(text))
    assert found is not None and found.behaviour == "oscillate"
    assert found.words == "curly ribbon"  # "glide" occurs under three labels


def test_a_behaviour_needing_a_direction_is_never_proposed(neighbours) -> None:
    text = "tail leading"
    assert neighbours.ranked(text)[0][0] == "reverse"
    assert neighbours.match(text, parse_slots(text)) is None


def test_nearest_unmatched_wordings_leave_it_unmatched(neighbours) -> None:
    text = "merry song"
    assert neighbours.match(text, parse_slots(text)) is None


def test_slots_that_contradict_or_add_numbers_rule_it_out(neighbours) -> None:
    assert not neighbours.consistent("oscillate", parse_slots("curly ribbon at 2 m/s"))
    assert not neighbours.consistent("oscillate", parse_slots("curly ribbon, stop"))
    assert neighbours.consistent("oscillate", parse_slots("glide along the curly ribbon"))


def test_without_informative_unread_words_nothing_is_proposed(neighbours) -> None:
    text = "glide along"  # "glide" occurs under three labels, "along" is a slot word
    assert neighbours.informative(parse_slots(text).unread) == []
    assert neighbours.match(text, parse_slots(text)) is None


def test_the_stage_binds_a_neighbour_match_and_says_how() -> None:
    profile = default_profile()
    embedder = WordEmbedder()
    stage = DecisionStage(profile, embedder=embedder, cache_dir=False,
                          neighbours=WordingNeighbours(profile.behaviours, embedder, REFERENCES,
                                                       min_similarity=0.5))
    compiled = stage.compile("glide along the curly ribbon")
    assert compiled.spec.behaviour == "oscillate" and compiled.spec.how == "neighbours"
    assert compiled.bound is not None and compiled.model_calls == 0
    off = DecisionStage(profile, embedder=embedder, cache_dir=False)  # the default: off
    assert off.compile("glide along the curly ribbon").spec.how == "no_match"
    assert off.neighbours() is None
