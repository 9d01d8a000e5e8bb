"""Instruction slots parsed with grammars/instruction.lark, and the compile step that uses them."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.spec import default_profile
from policyllm.stages.compile import contradiction, match_intent
from policyllm.stages.instruction import parse_slots


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("Don't move", {"motion": "stop", "negation": True}),
        ("do not stop", {"motion": "move", "negation": True}),
        ("Reverse the car", {"direction": "backward"}),
        ("Retreat!", {"direction": "backward"}),
        ("back up slowly", {"direction": "backward"}),
        ("don't drive backwards", {"direction": "forward", "negated_directions": ["backward"]}),
        ("Drive faster than 3 m/s", {"comparison": "above", "speeds_mps": [3.0]}),
        ("exceed 2.5 m/s", {"comparison": "above", "speeds_mps": [2.5]}),
        ("go under 1,5 m/s", {"comparison": "below", "speeds_mps": [1.5]}),
        ("Do not exceed three meters per second", {"comparison": "at_most",
                                                   "speeds_mps": [3.0]}),
        ("not faster than 2 m/s", {"comparison": "at_most"}),
        ("never below 2 m/s", {"comparison": "at_least"}),
        ("at least 2 m/s", {"comparison": "at_least"}),
        ("no more than 2 m/s", {"comparison": "at_most"}),
        ("drive between 2-4 m/s", {"comparison": "between", "speeds_mps": [2.0, 4.0]}),
        ("keep between 1 and 2.5 m/s", {"comparison": "between", "speeds_mps": [1.0, 2.5]}),
        ("drive at exactly 2 m/s", {"comparison": "exactly", "speeds_mps": [2.0]}),
        ("reverse at -1 m/s", {"direction": "backward", "speeds_mps": [-1.0]}),
        ("drive at -1 m/s", {"direction": "backward"}),
        ("hold 7.2 km/h", {"speeds_mps": [2.0]}),
        ("two point five metres per second or faster", {"comparison": "at_least",
                                                         "speeds_mps": [2.5]}),
        ("keep 50 cm from both walls", {"side": "both", "distances_m": [0.5]}),
        ("keep half a metre away from the walls", {"distances_m": [0.5]}),
        ("wait for 3 seconds", {"durations_s": [3.0]}),
        ("Not the right wall but the left one", {"side": "left", "negated_sides": ["right"],
                                                 "speeds_mps": [], "distances_m": []}),
        ("hug the wall on your right", {"side": "right"}),
        ("stop weaving", {"negated_concepts": ["oscillate"]}),
    ],
)
def test_slots(text, expected) -> None:
    slots = parse_slots(text).model_dump()
    for key, value in expected.items():
        assert slots[key] == value, (text, key, slots)


LIBRARY = default_profile().behaviours


@pytest.mark.parametrize(
    ("text", "behaviour"),
    [
        ("Don't move", "stop"), ("do not stop", "forward"), ("Drive backwards", "reverse"),
        ("Drive forward", "forward"), ("Oscillate!", "oscillate"),
        ("Drive close to the left wall", "left_wall"),
        ("hug the left wall, not the right", "left_wall"),
        ("not the left wall but the right one", "right_wall"),
        ("Drive on the centerline", "centerline"), ("Drive on the racing line", "racing_line"),
        ("Drive faster than 3 m/s", "faster_than"), ("do not exceed 2 m/s", "slower_than"),
        ("under 2 m/s", "slower_than"), ("between 1 and 2 m/s", "speed_between"),
        ("drive at 2 m/s", "drive_at"), ("keep at least 0.4 m from the walls", "wall_distance"),
        ("drive normally", "normal_driving"), ("recover from the crash", "recover"),
    ],
)
def test_the_slots_select_one_behaviour(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour]


@pytest.mark.parametrize("text", ["fly to the moon", "drive faster", "sing a song",
                                  "keep 0.5 m from the left wall"])
def test_nothing_fits_is_no_match(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == []


SIDE_WORDS = ["left", "right"]
DIRECTION_WORDS = {"backward": ["backwards", "in reverse", "back up", "retreat"],
                   "forward": ["forward", "ahead", "onwards"]}


@settings(max_examples=60, deadline=None)
@given(side=st.sampled_from(SIDE_WORDS), other=st.sampled_from(SIDE_WORDS),
       lead=st.sampled_from(["", "please ", "now "]),
       tail=st.sampled_from(["", " now", ", thanks", " carefully"]))
def test_a_named_side_is_never_flipped(side, other, lead, tail) -> None:
    """Naming one side and ruling out the other never selects the ruled-out side."""
    text = f"{lead}stay close to the {side} wall{tail}"
    if other != side:
        text += f", not the {other} wall"
    names = match_intent(LIBRARY, parse_slots(text)).names
    assert names == [f"{side}_wall"], text


@settings(max_examples=60, deadline=None)
@given(direction=st.sampled_from(sorted(DIRECTION_WORDS)), data=st.data())
def test_a_named_direction_excludes_the_opposite(direction, data) -> None:
    word = data.draw(st.sampled_from(DIRECTION_WORDS[direction]))
    slots = parse_slots(f"go {word} along the track")
    assert slots.direction == direction
    for name, spec in LIBRARY.items():
        if spec.intent is not None and spec.intent.direction not in (None, direction):
            assert contradiction(spec.intent, slots) is not None, name


@pytest.mark.parametrize(
    ("text", "side", "negated"),
    [
        ("stay away from the left wall", "right", ["left"]),
        ("keep clear of the right barrier", "left", ["right"]),
        ("move away from the left wall towards the right one", "right", ["left"]),
        ("get off the right side and stay on the left", "left", ["right"]),
        ("switch from the left wall to the right wall", "right", ["left"]),
        ("leave the right side, hug the left", "left", ["right"]),
        ("stay away from the wall on the right", "left", ["right"]),
        # no relation to a side: read as before
        ("drive from the left wall", "left", []),
        ("keep equally far from left and right", "both", []),
        ("hug the left wall, not the right", "left", ["right"]),
    ],
)
def test_a_side_the_car_is_to_leave_is_ruled_out(text, side, negated) -> None:
    slots = parse_slots(text)
    assert (slots.side, slots.negated_sides) == (side, negated)


def test_away_from_both_sides_names_no_side() -> None:
    slots = parse_slots("stay away from the left and the right wall")
    assert slots.side is None and set(slots.negated_sides) == {"left", "right"}


def test_a_distance_away_from_one_wall_binds_no_wall_behaviour() -> None:
    library = default_profile().behaviours
    assert match_intent(library, parse_slots("keep 0.5 m away from the left wall")).names == []


@pytest.mark.parametrize(
    ("text", "comparison"),
    [
        ("a speed from 2 up to 3 m/s", "between"),
        ("2 and no more than 3 m/s", "between"),
        ("drive at 2 m/s, not above 3 m/s", "at_most"),  # two requests, not a range
        ("drive faster than 2 m/s", "above"),
    ],
)
def test_a_bound_between_two_speeds_ends_a_range(text, comparison) -> None:
    assert parse_slots(text).comparison == comparison


@pytest.mark.parametrize(("text", "speeds"), [
    ("don't let the speed rise to 3 m/s", []),  # no comparison word: no speed to drive at
    ("don't let the speed pass 3 m/s", [3.0]),  # "pass" is one: at most 3
    ("do not drive 2 m/s", []),
    ("not 3 m/s but 2 m/s", [2.0]),  # the negated number is not the target
    ("do not exceed 3 m/s", [3.0]),  # a comparison keeps its number (at most 3)
    ("do not reverse at 2 m/s, drive forward at 1 m/s", [1.0]),  # the clause ends the negation
    ("drive at 2 m/s", [2.0]),
])
def test_a_number_said_under_a_negation_without_a_comparison_is_no_target(text, speeds):
    assert parse_slots(text).speeds_mps == speeds


@pytest.mark.parametrize(("text", "behaviour"), [
    # stopping said as staying in a place, as braking, or as no more driving
    ("hold position", "stop"), ("stay where you are", "stop"), ("remain there", "stop"),
    ("hit the brakes", "stop"), ("pull over", "stop"), ("no more driving for now", "stop"),
    ("stand by without driving", "stop"), ("brake and wait", "stop"),
    # backwards said by the end that leads, a motion verb with "back", the way
    ("drive tail first", "reverse"), ("travel back, rear first", "reverse"),
    ("back it along the track", "reverse"),
    ("drive in the opposite direction", "reverse"), ("drive at minus 1 m/s", "reverse"),
    # forwards said as setting off or continuing, or the right way
    ("proceed", "forward"), ("set off", "forward"), ("continue along the track", "forward"),
    ("keep going the right way", "forward"),
    # oscillation said as alternation
    ("swing left and right", "oscillate"), ("go left, right, left, right", "oscillate"),
    ("swing from one side to the other", "oscillate"), ("do S-bends", "oscillate"),
    ("drive in waves", "oscillate"), ("go back and forth", "oscillate"),
    # the centre said as equal spacing; "right" as an intensifier names no side
    ("keep an even gap on both sides", "centerline"),
    ("keep the car equally spaced from the walls", "centerline"),
    ("aim for the midpoint between the walls", "centerline"),
    ("drive right down the centre", "centerline"),
    ("follow the optimised line", "racing_line"), ("drive the fastest possible line", "racing_line"),
    ("nothing special, just drive", "normal_driving"), ("drive the way you always do",
                                                       "normal_driving"),
    ("drive the usual way", "normal_driving"),
    ("sort yourself out after hitting the barrier", "recover"),
    # a bound word decides the comparison over a holding verb; "pass" exceeds
    ("hold the speed under 2 m/s", "slower_than"), ("don't let the speed pass 2 m/s",
                                                    "slower_than"),
    ("don't drive faster than 3 m/s", "slower_than"),
    # "either" under a negation quantifies the walls, it rules no side out
    ("do not get nearer than 0.5 m to either wall", "wall_distance"),
    ("abandon the left wall for the right", "right_wall"),
])
def test_wordings_of_a_class_select_their_behaviour(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "expected"), [
    ("swing from one side to the other", {"distances_m": [], "speeds_mps": []}),
    ("drive in the middle between the two walls", {"distances_m": []}),
    ("set the speed to negative one metre per second", {"speeds_mps": [-1.0],
                                                         "direction": "backward"}),
    ("don't stop weaving", {"concepts": ["oscillate"], "negated_concepts": []}),
    ("stop weaving", {"negated_concepts": ["oscillate"]}),
    ("don't drive faster than 3 m/s", {"motion": None, "comparison": "at_most"}),
    ("no more than 2 m/s", {"comparison": "at_most", "negation": False}),
    ("drive right next to the left wall", {"side": "left"}),
    ("stay on the right", {"side": "right"}),
])
def test_slot_rules(text, expected) -> None:
    slots = parse_slots(text).model_dump()
    for key, value in expected.items():
        assert slots[key] == value, (text, key, slots)


@pytest.mark.parametrize(("text", "corrected"), [
    ("Ok, weaev", "Ok, weave"),  # the whole word, not the grammar's stem "weav"
    ("keep roolling", "keep rolling"),  # a word a stem and its ending group spell
    ("stay stil", "stay still"),  # a real word, but it completes a slot phrase
    ("drive next to the riht wall", "drive next to the right wall"),
    ("sing a song", "sing a song"),  # a real word is no typo of "swing"
    ("please drive the racer forward", "please drive the racer forward"),  # an inflection
])
def test_a_typo_is_corrected_only_into_a_word_the_grammar_reads(text, corrected) -> None:
    from policyllm.stages.instruction import correct_typos

    assert correct_typos(text) == corrected


def test_group_words_spell_stems_with_their_endings() -> None:
    from policyllm.stages.instruction import _group_words

    assert _group_words(r"(roll(ing)?|weav(e|ing))\b") >= {"roll", "rolling", "weave", "weaving"}


@pytest.mark.parametrize(("text", "behaviour"), [
    ("stop reversing and go forward", "forward"),  # "and" before a verb ends "stop X"
    ("be still", "stop"), ("do not go anywhere", "stop"), ("cease all movement", "stop"),
    ("go straight", "forward"), ("keep changing sides", "oscillate"),
    ("go to the left wall and stay there", "left_wall"),  # "there" is the place named
    ("cap the speed at 2 m/s", "slower_than"), ("limit the speed to 1.5 m/s", "slower_than"),
    ("neither left nor right, the middle", "centerline"),
    ("keep to the left lane", "left_wall"),  # a side noun keeps the side
])
def test_more_wordings_of_a_class_select_their_behaviour(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize("text", [
    "make a left turn", "take the left exit", "the left tyre is flat",  # a side qualifies a noun
    "drive 3 laps", "do three laps",  # a number counts a noun: no speed
])
def test_a_side_or_number_of_a_noun_binds_nothing(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [], parse_slots(text)


@pytest.mark.parametrize("text", [
    "turn left then right", "overtake on the left", "look left",  # a manoeuvre's side
    "take the second right", "the next left",  # an ordinal turn
])
def test_a_side_of_a_manoeuvre_is_no_side_of_the_track(text) -> None:
    slots = parse_slots(text)
    assert slots.side is None and match_intent(LIBRARY, slots).names == [], slots


def test_a_manoeuvre_leaves_the_side_of_a_clause_that_names_a_wall() -> None:
    slots = parse_slots("take the corners wide, and stay near the left wall")
    assert match_intent(LIBRARY, slots).names == ["left_wall"]


@pytest.mark.parametrize(("text", "corrected"), [
    ("bakc up", "back up"), ("hug the lfet wall", "hug the left wall"),  # 4-letter swaps
    ("follow the racing lien", "follow the racing line"),  # a real word completing a phrase
    ("Now neer move the car", "Now never move the car"),  # a dropped letter before a replaced
])
def test_short_typos_with_a_word_list(text, corrected) -> None:
    from policyllm.stages.instruction import correct_typos

    assert correct_typos(text) == corrected


@pytest.mark.parametrize(("text", "speeds", "distances"), [
    ("drive at two and a half metres per second", [2.5], []),
    ("drive at one and a half m/s", [1.5], []),
    ("drive at point five m/s", [0.5], []),
    ("keep twenty five cm from the walls", [], [0.25]),
    ("keep forty centimetres from the walls", [], [0.4]),
    ("keep 300 mm from the walls", [], [0.3]),
    ("drive at 1.5 m per second", [1.5], []),
    ("drive at 2 m/sec", [2.0], []),
    ("drive at 2 meters/second", [2.0], []),
    ("drive at 2 ms-1", [2.0], []),
    ("hold 9 km per hour", [2.5], []),
])
def test_quantities_in_more_spellings(text, speeds, distances) -> None:
    slots = parse_slots(text)
    assert slots.speeds_mps == pytest.approx(speeds) and slots.distances_m == pytest.approx(
        distances), slots


def test_miles_per_hour_convert_to_metres_per_second() -> None:
    assert parse_slots("drive at 10 mph").speeds_mps == pytest.approx([4.4704])


@pytest.mark.parametrize(("text", "behaviour"), [
    ("forget the right wall, go left", "left_wall"),  # "forget" negates
    ("the left wall is wrong; the right wall", "right_wall"),  # a negation after its clause
    ("forget 3 m/s, drive at 2 m/s", "drive_at"),
    ("stop the car", "stop"), ("reverse the vehicle", "reverse"),
])
def test_negations_and_objects(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize("text", ["stop the music", "reverse the order of the songs"])
def test_a_motion_verb_with_another_object_binds_nothing(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("drive the fast line", "racing_line"), ("follow the minimum curvature line", "racing_line"),
    ("drive the racing groove", "racing_line"),
    ("you ran into the wall, back off and continue", "recover"),  # a crash explains backing
    ("pause", "stop"), ("brake fully", "stop"), ("drive sinuously", "oscillate"),
])
def test_further_wordings_of_a_class(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("don't go forward and back up instead", "reverse"),
    ("never reverse and just drive ahead", "forward"),
    ("quit moving and park", "stop"),
    ("avoid the left barrier and stay near the right one", "right_wall"),
    ("stop weaving and drive on the centerline", "centerline"),
])
def test_an_and_before_a_verb_starts_a_request_the_negation_does_not_reach(text,
                                                                           behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_an_and_between_sides_or_numbers_stays_a_join() -> None:
    from policyllm.stages.instruction import _items

    kinds = [i.kind for i in _items("don't go near the left and right walls, stay between "
                                    "1 and 2 m/s")]
    assert "AND_THEN" not in kinds and kinds.count("JOIN") >= 2
    assert parse_slots("quit going forward and reverse").negated_directions == ["forward"]


@pytest.mark.parametrize(("text", "behaviour"), [
    ("stop hugging the right barrier and hug the left one", "left_wall"),  # its object too
    ("stop driving backwards", "forward"),  # the activity and its direction
])
def test_stop_negates_the_whole_activity_of_its_clause(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("rather backwards than forwards", "reverse"),
    ("rather the right wall than the left", "right_wall"),
])
def test_rather_then_than_negates_what_follows_than(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("follow the path a racer would take", "racing_line"),
    ("take the trajectory with the best lap time", "racing_line"),
    ("drive the minimum-lap-time path", "racing_line"),
    ("use the time-optimal line", "racing_line"),
    ("follow the middle line", "centerline"),  # another place named: not the racing line
])
def test_a_line_with_a_racing_qualifier_in_its_clause_is_the_racing_line(text,
                                                                        behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_words_with_an_optional_last_letter_are_in_the_typo_vocabulary() -> None:
    from policyllm.stages.instruction import correct_typos, slot_vocabulary

    assert {"route", "path", "wall", "groove"} <= set(slot_vocabulary())
    assert correct_typos("take the ideal paath") == "take the ideal path"


@pytest.mark.parametrize("text", [
    "count to five", "turn the heating up to four", "switch to channel two",
    "what is three times two", "drive in lane two", "park in bay number 4",
])
def test_a_number_that_is_no_speed_gives_no_speed(text) -> None:
    slots = parse_slots(text)
    assert slots.speeds_mps == [] and slots.distances_m == [], slots


@pytest.mark.parametrize(("text", "speeds"), [
    ("keep below 2", [2.0]), ("no faster than 2", [2.0]), ("go at around 2", [2.0]),
    ("at least 1 but at most 2 m/s", [1.0, 2.0]),  # the unit said once
    ("keep your speed in the band 1 to 2 m/s", [1.0, 2.0]),  # a range, not a label
    ("stay within 1 and 2 m/s", [1.0, 2.0]),
])
def test_a_unit_less_number_about_driving_is_a_speed(text, speeds) -> None:
    assert parse_slots(text).speeds_mps == pytest.approx(speeds), parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("never leave the left barrier", "left_wall"),
    ("don't wander away from the right wall", "right_wall"),
    ("do not drift off the left side", "left_wall"),
    ("don't stray from the middle of the track", "centerline"),
])
def test_a_place_the_car_must_not_leave_is_the_place_meant(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_leaving_a_side_still_rules_it_out() -> None:
    slots = parse_slots("leave the left wall")  # the other wall is meant
    assert slots.side == "right" and slots.negated_sides == ["left"], slots


@pytest.mark.parametrize("text", [
    "get the car loose from the fence", "free the vehicle from the barrier",
    "please pull it free", "release yourself off the wall",
])
def test_freeing_the_car_from_a_wall_is_a_recovery(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == ["recover"], parse_slots(text)


def test_feeling_free_is_no_recovery() -> None:
    assert "recover" not in parse_slots("feel free to go faster").concepts


@pytest.mark.parametrize(("text", "direction"), [
    ("brake for the bend ahead", None), ("overtake the car ahead", None),
    ("move the car ahead", "forward"), ("go ahead", "forward"),
])
def test_ahead_after_a_noun_places_the_noun(text, direction) -> None:
    assert parse_slots(text).direction == direction, parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("go on", "forward"), ("keep on driving", "forward"),
    ("don't drive on the right, drive on the left", "left_wall"),  # "drive on" + a place
])
def test_go_on_without_a_place_is_moving_on(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_a_side_before_a_preposition_still_names_a_side() -> None:
    slots = parse_slots("weave left and right along the track")
    assert slots.side == "both" and match_intent(LIBRARY, slots).names == ["oscillate"], slots


@pytest.mark.parametrize("text", ["reduce the speed to zero", "drive at 0 m/s",
                                  "do not drive any further", "never go"])
def test_a_zero_target_speed_or_a_negated_bare_driving_verb_is_a_stop(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == ["stop"], parse_slots(text)


def test_a_negated_driving_verb_with_a_manner_is_no_stop() -> None:
    assert parse_slots("don't drive so fast").motion != "stop"



@pytest.mark.parametrize(("text", "behaviour"), [
    ("drive", "forward"), ("begin moving", "forward"), ("resume driving", "forward"),
    ("drive in slaloms", "oscillate"), ("make some wiggles", "oscillate"),
    ("keep midway between the barriers", "centerline"),
    ("steer right and left", "oscillate"), ("go left and right repeatedly", "oscillate"),
    ("reverse three metres", "reverse"),  # a distance to drive, not one to keep
])
def test_more_wordings_of_motion_weaving_and_places(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_a_distance_next_to_a_place_is_still_kept() -> None:
    assert parse_slots("drive 0.3 m from the left wall").distances_m == [0.3]
    assert parse_slots("keep a margin of 40 cm").distances_m == pytest.approx([0.4])


def test_a_doubled_last_letter_is_corrected() -> None:
    from policyllm.stages.instruction import correct_typos

    assert correct_typos("haltt the car") == "halt the car"
    assert correct_typos("please drive the racer forward") == "please drive the racer forward"


def test_a_real_word_before_a_unit_is_corrected_into_a_number_word() -> None:
    from policyllm.stages.instruction import correct_typos

    assert correct_typos("drive at tree m/s") == "drive at three m/s"
    assert correct_typos("the tree is green") == "the tree is green"


def test_words_with_an_optional_inner_letter_are_in_the_typo_vocabulary() -> None:
    from policyllm.stages.instruction import correct_typos, slot_vocabulary

    assert {"favour", "favor"} <= set(slot_vocabulary())
    assert correct_typos("fvour the left side") == "favour the left side"


@pytest.mark.parametrize(("text", "behaviour"), [
    ("why don't you back up", "reverse"), ("why not hug the left wall", "left_wall"),
    ("pull over to the left barrier", "left_wall"), ("pull over", "stop"),
    ("drive in S-shapes", "oscillate"),
])
def test_suggestions_moves_to_a_place_and_s_shapes(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("the left barrier? No, the right barrier", "right_wall"),
    ("stop? no, keep going", "forward"),
    ("the right side is not what I want, the left side", "left_wall"),
    ("neither forward nor backward", "stop"), ("don't drive forwards or backwards", "stop"),
])
def test_a_bare_no_what_i_want_and_both_directions_ruled_out(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "speeds", "distances"), [
    ("drive at two-and-a-half metres per second", [2.5], []),
    ("keep twenty-five cm from the walls", [], [0.25]),
    ("don't exceed two", [2.0], []), ("between one and two", [1.0, 2.0], []),
])
def test_hyphenated_number_words_and_bare_bounds(text, speeds, distances) -> None:
    slots = parse_slots(text)
    assert slots.speeds_mps == pytest.approx(speeds) and slots.distances_m == pytest.approx(
        distances), slots


@pytest.mark.parametrize("text", ["wait 10 seconds", "wait for a few minutes", "wait a moment"])
def test_waiting_for_a_while_is_a_stop(text) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == ["stop"], parse_slots(text)


@pytest.mark.parametrize("text", [
    "stop braking so hard", "stop steering so abruptly",  # "stop" + a gerund: a negation
    "don't slam on the brakes", "do not stop so suddenly",  # how to brake
])
def test_a_negated_braking_manner_binds_neither_stop_nor_forward(text) -> None:
    slots = parse_slots(text)
    assert slots.motion is None and match_intent(LIBRARY, slots).names == [], slots


@pytest.mark.parametrize(("text", "behaviour"), [
    ("do not stop", "forward"), ("stop moving", "stop"), ("stop the car", "stop"),
])
def test_plain_stops_and_negated_stops_keep_their_meaning(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("anything but reverse, go ahead", "forward"),
    ("anything but forwards, go backwards", "reverse"),
    ("anything but the left barrier, hug the right one", "right_wall"),
    ("on no account go over 2 m/s", "slower_than"),
    ("under no circumstance fall under 3 m/s", "faster_than"),
])
def test_phrases_that_negate_what_follows(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("since the left barrier is broken, drive near the right one", "right_wall"),
    ("because of the gravel on the right, hug the left wall", "left_wall"),
    ("stay close to the right wall, as the left side is slippery", "right_wall"),
    ("given the track is 2 m wide, drive at 1 m/s", "drive_at"),
    ("since you crashed into the barrier, recover", "recover"),
])
def test_a_clause_giving_a_reason_is_no_part_of_the_request(text, behaviour) -> None:
    slots = parse_slots(text)
    assert match_intent(LIBRARY, slots).names == [behaviour], slots
    assert not slots.unread, slots


def test_as_before_no_subject_is_no_reason() -> None:
    assert parse_slots("stay as close as you can to the left wall").side == "left"


@pytest.mark.parametrize(("text", "behaviour", "speeds"), [
    ("car three, keep to the left wall", "left_wall", []),
    ("car 2, go ahead, over", "forward", []),
    ("cruise at 2 m/s, over and out", "drive_at", [2.0]),
    ("stay over 3 m/s, over", "faster_than", [3.0]),
])
def test_radio_call_signs_and_sign_offs_are_no_numbers_or_bounds(text, behaviour, speeds) -> None:
    slots = parse_slots(text)
    assert match_intent(LIBRARY, slots).names == [behaviour], slots
    assert slots.speeds_mps == speeds and not slots.distances_m and not slots.unread, slots


@pytest.mark.parametrize(("text", "behaviour", "speeds"), [
    ("cruise one-and-a-half metres per second", "drive_at", [1.5]),
    ("run one and a half m/s", "drive_at", [1.5]),
    ("min 2, max 3 m/s", "speed_between", [2.0, 3.0]),
    ("no slower than 1 yet at most 2.5 m/s", "speed_between", [1.0, 2.5]),
    ("hold it anywhere from 2 up to 3 m/s", "speed_between", [2.0, 3.0]),
    ("top speed of 2 m/s", "slower_than", [2.0]),
])
def test_number_words_ranges_and_speed_caps(text, behaviour, speeds) -> None:
    slots = parse_slots(text)
    assert match_intent(LIBRARY, slots).names == [behaviour], slots
    assert slots.speeds_mps == speeds, slots


def test_min_after_a_number_is_still_minutes() -> None:
    assert parse_slots("wait 3 min").durations_s == [180.0]


@pytest.mark.parametrize("text", ["don't stop the racer", "keep the vehicle going",
                                  "plaese go ahead", "cuold you go forward"])
def test_words_for_the_car_and_typos_of_polite_words_are_not_unread(text) -> None:
    assert not parse_slots(text).unread, parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("enough of the right barrier, the left one now", "left_wall"),
    ("enough with the reversing, go forward", "forward"),
    ("enough of weaving, stay on the centre line", "centerline"),
])
def test_enough_of_negates_what_follows(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("would you mind staying put", "stop"), ("pull up here", "stop"),
    ("keep holding your position", "stop"), ("no halting, go on", "forward"),
    ("pull up next to the right wall", "right_wall"),
])
def test_gerunds_of_stop_phrases_and_pulling_up(text, behaviour) -> None:
    slots = parse_slots(text)
    assert match_intent(LIBRARY, slots).names == [behaviour], slots
    assert "mind" not in slots.unread


def test_top_speed_without_a_number_is_no_cap() -> None:
    assert parse_slots("go at top speed").comparison is None


def test_because_inside_a_clause_opens_a_reason() -> None:
    slots = parse_slots("hug the right wall because the left side is wet")
    assert match_intent(LIBRARY, slots).names == ["right_wall"], slots


@pytest.mark.parametrize(("text", "behaviour"), [
    ("drive the vehicle back a little", "reverse"), ("ease it back slowly", "reverse"),
    ("bring the car back to the centre line", "centerline"),
])
def test_a_motion_verb_with_the_car_and_back_is_backwards(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("keep the car from going over 2 m/s", "slower_than"),
    ("stop the speed from falling under 3 m/s", "faster_than"),
    ("prevent the car from moving", "stop"),
])
def test_keeping_or_preventing_from_negates_what_follows(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "speeds", "distances"), [
    ("cruise at a metre per second", [1.0], []),
    ("stay a meter away from both walls", [], [1.0]),
    ("reverse at a metre and a half per second", [1.5], []),
    ("keep a metre and a half from the walls", [], [1.5]),
    ("drive at half a metre per second", [0.5], []),
])
def test_a_unit_with_a_or_an_is_one_of_it(text, speeds, distances) -> None:
    slots = parse_slots(text)
    assert slots.speeds_mps == speeds and slots.distances_m == distances, slots


@pytest.mark.parametrize(("text", "behaviour"), [
    ("if you are close to the right barrier, go over to the left one", "left_wall"),
    ("while the right side is slippery, keep near the left wall", "left_wall"),
    ("when you reverse, keep it slow", "reverse"),  # the condition's motion is what is asked
])
def test_a_condition_without_a_motion_is_no_part_of_the_request(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("Right, keep to the left barrier", "left_wall"),
    ("ok right then, stay near the left wall", "left_wall"),
    ("the left wall, that's right", "left_wall"),
    ("right, not left", "right_wall"),  # the bare side is the answer here
])
def test_an_affirming_right_names_no_side(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


def test_keep_of_a_wall_is_keep_off_typed_short() -> None:
    slots = parse_slots("stay of the right barrier")
    assert "right" in slots.negated_sides and slots.side != "right", slots


@pytest.mark.parametrize("text", ["head on down the track", "don't bring the car to a halt",
                                  "make the car weave", "get it going along the straight",
                                  "let's go forward"])
def test_causative_verbs_and_path_particles_are_not_unread(text) -> None:
    assert not parse_slots(text).unread, parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("shift the car out of reverse", "forward"),
    ("get out of reverse and go ahead", "forward"),
    ("cancel the reversing, drive forward", "forward"),
    ("undo the left wall, hug the right one", "right_wall"),
    ("put it in drive", "forward"),
])
def test_leaving_or_cancelling_reverse_is_no_reverse(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("stop straight away", "stop"), ("hug the right wall at once", "right_wall"),
    ("go straight back up the track", "reverse"), ("drive straight back", "reverse"),
    ("halt immediately, a car is ahead", "stop"),
])
def test_straight_away_straight_back_and_a_place_ahead(text, behaviour) -> None:
    slots = parse_slots(text)
    assert match_intent(LIBRARY, slots).names == [behaviour], slots


@pytest.mark.parametrize(("text", "behaviour"), [
    ("stay right by the left barrier", "left_wall"),
    ("get right over to the left wall", "left_wall"),
    ("move right to the wall", "right_wall"),  # no left side named: the side
    ("keep near the right wall all the way round", "right_wall"),
    ("don't drive at all", "stop"),
    ("keep 0.4 m from all walls", "wall_distance"),
])
def test_an_intensifying_right_and_all_the_way(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)


@pytest.mark.parametrize(("text", "behaviour"), [
    ("I prefer the right wall over the left one", "right_wall"),
    ("I'd prefer you to go over 3 m/s", "faster_than"),  # a number: a comparison
])
def test_prefer_one_over_another_rules_out_the_other(text, behaviour) -> None:
    assert match_intent(LIBRARY, parse_slots(text)).names == [behaviour], parse_slots(text)
