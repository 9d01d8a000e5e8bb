"""Template families of instruction wordings, one target behaviour (and MPC memory) each.

A family is one way of saying a thing (synonyms, word order, a negation, a quantity style);
its templates are expanded with the fillers below. Families, not single wordings, are split
into train, dev and test (:mod:`.generate`), so a test wording never shares its phrasing with a
wording anything was tuned on. Each family states the slots its wordings carry (what a correct
reading of them finds), independently of the parser.

Placeholders: ``{please}`` politeness, ``{car}`` the car, ``{go}`` a motion verb, ``{v}`` /
``{v2}`` a speed with its unit, ``{vn}`` a bare speed number, ``{d}`` a distance with its
unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Family", "FAMILIES", "FILLERS", "LOCKED_TEST_FAMILIES", "FIRST_LOOK_FAMILIES",
           "FRESH_FAMILIES", "SECOND_FRESH_FAMILIES", "THIRD_FRESH_FAMILIES",
           "FOURTH_FRESH_FAMILIES"]


@dataclass(frozen=True)
class Family:
    """One family of wordings and what they mean."""

    id: str
    behaviour: str | None  # library behaviour meant; None: none fits (unmatched)
    memory: str | None  # the MPC memory that serves it (None: no memory)
    templates: tuple[str, ...]
    slots: dict[str, object] = field(default_factory=dict)  # direction, side, negation, ...
    speeds: tuple[float, ...] = ()  # [m/s] values {v} takes (pairs for {v}/{v2})
    distances: tuple[float, ...] = ()  # [m] values {d} takes
    split: str | None = None  # a fixed split (the locked test families); None: by seeded order


FILLERS: dict[str, tuple[str, ...]] = {
    "please": ("", "please ", "Please ", "now ", "ok, ", "hey, ", "I want you to ", "Can you "),
    "car": ("the car", "the vehicle", "your car", "the racer", "it", "yourself"),
    "go": ("drive", "go", "travel", "move", "run", "head"),
}

_B = "backward"
_F = "forward"

_SEEDED_FAMILIES: tuple[Family, ...] = (
    # ------------------------------------------------------------------ stop
    Family("stop.imperative", "stop", "stop", (
        "{please}stop {car}", "{please}halt", "{please}stop", "{please}bring {car} to a stop",
        "{please}stop {car} right here", "Stop!", "{please}halt {car} now"),
        {"motion": "stop"}),
    Family("stop.stand_still", "stop", "stop", (
        "{please}stand still", "{please}stay still", "{please}keep still",
        "{please}come to a standstill", "{please}stay put", "{please}remain stationary",
        "{please}be stationary"), {"motion": "stop"}),
    Family("stop.negated_motion", "stop", "stop", (
        "{please}don't move", "{please}do not move {car}", "Don't move!", "{please}do not budge",
        "{please}don't roll", "no moving, {please}", "{please}never move {car}"),
        {"motion": "stop", "negation": True}),
    Family("stop.park", "stop", "stop", (
        "{please}park {car}", "{please}park here", "{please}freeze", "{please}come to rest",
        "{please}be motionless", "{please}park {car} and wait", "{please}stay parked"),
        {"motion": "stop"}),
    Family("stop.zero_speed", "stop", "stop", (
        "{please}come to a full stop", "{please}make a full stop", "{please}full stop",
        "{please}stop completely", "{please}halt completely", "{please}stop and stay stopped"),
        {"motion": "stop"}),
    # ------------------------------------------------------------------ reverse
    Family("reverse.word_reverse", "reverse", "reverse", (
        "{please}reverse {car}", "{please}reverse", "{please}{go} in reverse",
        "{please}put {car} in reverse", "{please}reverse slowly", "{please}reverse along the track"),
        {"direction": _B}),
    Family("reverse.backwards", "reverse", "reverse", (
        "{please}{go} backwards", "{please}{go} backward", "{please}drive {car} backwards",
        "{please}roll backwards", "{please}{go} backwards slowly", "backwards, {please}"),
        {"direction": _B}),
    Family("reverse.back_up", "reverse", "reverse", (
        "{please}back up", "{please}back {car} up", "{please}back up a bit",
        "{please}back up slowly", "{please}back away", "{please}back off"),
        {"direction": _B}),
    Family("reverse.retreat", "reverse", "reverse", (
        "{please}retreat", "{please}retreat along the track", "{please}{go} rearwards",
        "{please}move astern", "{please}retreat slowly", "{please}drive rearward"),
        {"direction": _B}),
    Family("reverse.with_speed", "reverse", "reverse", (
        "{please}reverse at {v}", "{please}{go} backwards at {v}", "{please}back up at {v}",
        "{please}drive in reverse with {v}", "{please}reverse with a speed of {v}"),
        {"direction": _B}, speeds=(0.5, 1.0, 1.5)),
    Family("reverse.negative_speed", "reverse", "reverse", (
        "{please}drive at -{v}", "{please}set the speed to -{v}", "{please}{go} at -{v}",
        "{please}hold -{v}", "speed -{v}, {please}"),
        {"direction": _B}, speeds=(0.5, 1.0, 2.0)),
    Family("reverse.not_forward", "reverse", "reverse", (
        "{please}don't {go} forward, {go} backwards", "not forwards but backwards, {please}",
        "{please}{go} backwards instead of forwards", "{please}reverse, do not drive ahead",
        "instead of going forward, {please}back up"),
        {"direction": _B, "negation": True}),
    # ------------------------------------------------------------------ forward
    Family("forward.plain", "forward", "drive_normally", (
        "{please}{go} forward", "{please}drive forward", "{please}{go} forwards",
        "{please}move ahead", "{please}{go} ahead", "{please}drive {car} forward"),
        {"direction": _F}),
    Family("forward.keep_going", "forward", "drive_normally", (
        "{please}keep going", "{please}keep moving", "{please}carry on driving",
        "{please}keep rolling", "{please}keep moving forward", "{please}drive on"),
        {"motion": "move"}),
    Family("forward.not_stop", "forward", "drive_normally", (
        "{please}do not stop", "{please}don't stop", "{please}never stop", "don't halt, {please}",
        "{please}don't stand still", "{please}do not stay still", "no stopping, {please}"),
        {"motion": "move", "negation": True}),
    Family("forward.not_backwards", "forward", "drive_normally", (
        "{please}don't {go} backwards", "{please}do not reverse", "not backwards, {please}",
        "{please}{go} forward, not in reverse", "{please}never reverse, {go} ahead",
        "{please}{go} ahead instead of backing up"),
        {"direction": _F, "negation": True}),
    Family("forward.onwards", "forward", "drive_normally", (
        "{please}{go} onwards", "{please}advance", "{please}advance along the track",
        "{please}{go} onward", "{please}push on ahead", "{please}head onwards"),
        {"direction": _F}),
    # ------------------------------------------------------------------ oscillate
    Family("oscillate.word", "oscillate", "oscillate", (
        "{please}oscillate", "Oscillate!", "{please}oscillate on the track",
        "{please}start oscillating", "{please}make {car} oscillate", "{please}{go} oscillating"),
        {}),
    Family("oscillate.weave", "oscillate", "oscillate", (
        "{please}weave", "{please}weave across the track", "{please}weave left and right",
        "{please}start weaving", "{please}weave around", "{please}{go} weaving"), {}),
    Family("oscillate.zigzag", "oscillate", "oscillate", (
        "{please}zig-zag", "{please}zigzag across the track", "{please}drive in a zigzag",
        "{please}zig zag along", "Zigzag!", "{please}make a zig-zag line"), {}),
    Family("oscillate.side_to_side", "oscillate", "oscillate", (
        "{please}swerve from side to side", "{please}{go} from side to side",
        "{please}move side to side", "{please}swerve left and right",
        "{please}sway from side to side", "{please}rock from side to side"), {}),
    Family("oscillate.snake", "oscillate", "oscillate", (
        "{please}snake along the track", "{please}slalom", "{please}wiggle left and right",
        "{please}do a slalom", "{please}drive like a snake", "{please}wobble across the lane"),
        {}),
    # ------------------------------------------------------------------ left wall
    Family("left_wall.close", "left_wall", "near_wall", (
        "{please}drive close to the left wall", "{please}stay close to the left wall",
        "{please}{go} near the left wall", "{please}keep close to the left barrier",
        "{please}drive next to the left wall", "{please}stay near the left boundary"),
        {"side": "left"}),
    Family("left_wall.hug", "left_wall", "near_wall", (
        "{please}hug the left wall", "{please}hug the left side", "{please}hug the wall on the left",
        "{please}skim the left barrier", "{please}hug the left edge of the track"),
        {"side": "left"}),
    Family("left_wall.keep_left", "left_wall", "near_wall", (
        "{please}keep to the left", "{please}keep left", "{please}stay on the left side",
        "{please}drive on the far left", "{please}keep to the left side of the track",
        "{please}favour the left side"), {"side": "left"}),
    Family("left_wall.not_right", "left_wall", "near_wall", (
        "{please}not the right wall but the left one", "{please}hug the left wall, not the right",
        "{please}stay close to the left wall instead of the right",
        "left wall, not right wall, {please}", "{please}don't drive near the right wall, "
        "drive near the left wall"), {"side": "left", "negation": True}),
    Family("left_wall.order", "left_wall", "near_wall", (
        "the left wall: {please}stay close to it", "close to the left wall, {please}",
        "left wall, close, {please}", "along the left wall, {please}",
        "{please}to the left wall, stay close"), {"side": "left"}),
    # ------------------------------------------------------------------ right wall
    Family("right_wall.close", "right_wall", "near_wall", (
        "{please}drive close to the right wall", "{please}stay close to the right wall",
        "{please}{go} near the right wall", "{please}keep close to the right barrier",
        "{please}drive next to the right wall", "{please}stay near the right boundary"),
        {"side": "right"}),
    Family("right_wall.hug", "right_wall", "near_wall", (
        "{please}hug the right wall", "{please}hug the right side",
        "{please}hug the wall on the right", "{please}skim the right barrier",
        "{please}hug the right edge of the track"), {"side": "right"}),
    Family("right_wall.keep_right", "right_wall", "near_wall", (
        "{please}keep to the right", "{please}keep right", "{please}stay on the right side",
        "{please}drive on the far right", "{please}keep to the right side of the track",
        "{please}favour the right side"), {"side": "right"}),
    Family("right_wall.not_left", "right_wall", "near_wall", (
        "{please}not the left wall but the right one", "{please}hug the right wall, not the left",
        "{please}stay close to the right wall instead of the left",
        "right wall, not left wall, {please}", "{please}don't drive near the left wall, "
        "drive near the right wall"), {"side": "right", "negation": True}),
    Family("right_wall.starboard", "right_wall", "near_wall", (
        "{please}stay close to the right-hand wall", "{please}drive along the right-hand barrier",
        "{please}keep tight to the right wall", "{please}brush the right wall",
        "{please}stay tight on the right"), {"side": "right"}),
    # ------------------------------------------------------------------ centerline
    Family("centerline.word", "centerline", "centerline", (
        "{please}drive on the centerline", "{please}follow the centerline",
        "{please}stay on the centreline", "{please}keep to the centerline",
        "{please}track the center line", "{please}drive along the centre line"), {}),
    Family("centerline.middle", "centerline", "centerline", (
        "{please}stay in the middle of the track", "{please}drive in the middle",
        "{please}keep to the middle of the road", "{please}{go} down the middle",
        "{please}stay in the middle of the lane", "{please}drive in the middle of the track"),
        {}),
    Family("centerline.centered", "centerline", "centerline", (
        "{please}stay centered", "{please}keep {car} centred on the track",
        "{please}drive centrally", "{please}stay in the center of the track",
        "{please}keep centered between the walls", "{please}drive in the centre"), {}),
    Family("centerline.equal", "centerline", "centerline", (
        "{please}keep the same distance to both walls", "{please}stay equally far from both walls",
        "{please}drive equidistant from the walls", "{please}stay halfway between the walls",
        "{please}keep equally far from left and right"), {}),
    Family("centerline.not_walls", "centerline", "centerline", (
        "{please}not near a wall, in the middle", "{please}drive in the middle, not at the sides",
        "{please}stay in the center instead of at the edge",
        "{please}don't hug a wall, stay in the middle"), {"negation": True}),
    # ------------------------------------------------------------------ racing line
    Family("racing_line.word", "racing_line", "racing_line", (
        "{please}drive on the racing line", "{please}follow the racing line",
        "{please}stay on the racing line", "{please}stick to the racing line",
        "{please}keep to the racing line", "{please}track the racing line"), {}),
    Family("racing_line.race_line", "racing_line", "racing_line", (
        "{please}follow the race line", "{please}drive the raceline", "{please}stick to the race line",
        "{please}stay on the race line", "{please}hold the race line"), {}),
    Family("racing_line.optimal", "racing_line", "racing_line", (
        "{please}take the optimal line", "{please}follow the ideal line",
        "{please}drive the optimal path", "{please}stay on the ideal racing line",
        "{please}follow the fastest line", "{please}take the best line around the track"), {}),
    Family("racing_line.reference", "racing_line", "racing_line", (
        "{please}follow the reference line", "{please}track the reference path",
        "{please}stay on the reference trajectory", "{please}hold the optimal trajectory",
        "{please}drive along the optimum line"), {}),
    # ------------------------------------------------------------------ faster than
    Family("faster.than", "faster_than", "faster", (
        "{please}drive faster than {v}", "{please}{go} faster than {v}",
        "{please}be faster than {v}", "{please}drive quicker than {v}"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 4.5, 2.5)),
    Family("faster.above", "faster_than", "faster", (
        "{please}{go} above {v}", "{please}keep your speed above {v}",
        "{please}stay above {v}", "{please}drive at more than {v}",
        "{please}keep the speed over {v}"), {"comparison": "above"}, speeds=(1.5, 3.0, 4.0)),
    Family("faster.exceed", "faster_than", "faster", (
        "{please}exceed {v}", "{please}drive exceeding {v}", "{please}go beyond {v}",
        "{please}exceed a speed of {v}", "{please}make sure you exceed {v}"),
        {"comparison": "above"}, speeds=(2.0, 3.5, 5.0)),
    Family("faster.at_least", "faster_than", "faster", (
        "{please}drive at least {v}", "{please}go at least {v}", "{please}{go} {v} or faster",
        "{please}keep a minimum of {v}", "{please}drive no slower than {v}"),
        {"comparison": "at_least"}, speeds=(2.0, 3.0, 1.5)),
    Family("faster.words", "faster_than", "faster", (
        "{please}drive faster than {vw}", "{please}{go} above {vw}", "{please}exceed {vw}"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 4.0, 2.5)),
    Family("faster.not_slower", "faster_than", "faster", (
        "{please}don't drive slower than {v}", "{please}never go below {v}",
        "{please}do not drop under {v}", "{please}not less than {v}"),
        {"comparison": "at_least", "negation": True}, speeds=(2.0, 3.0)),
    # ------------------------------------------------------------------ slower than
    Family("slower.than", "slower_than", "slower", (
        "{please}drive slower than {v}", "{please}{go} slower than {v}",
        "{please}be slower than {v}", "{please}drive less fast than {v}"),
        {"comparison": "below"}, speeds=(1.0, 2.0, 1.5, 2.5)),
    Family("slower.below", "slower_than", "slower", (
        "{please}stay below {v}", "{please}keep under {v}", "{please}{go} under {v}",
        "{please}keep the speed below {v}", "{please}drive at less than {v}"),
        {"comparison": "below"}, speeds=(1.0, 2.0, 3.0)),
    Family("slower.not_exceed", "slower_than", "slower", (
        "{please}do not exceed {v}", "{please}don't exceed {v}", "{please}never exceed {v}",
        "{please}don't go faster than {v}", "{please}do not drive above {v}",
        "{please}never go over {v}"),
        {"comparison": "at_most", "negation": True}, speeds=(1.5, 2.0, 3.0)),
    Family("slower.at_most", "slower_than", "slower", (
        "{please}drive at most {v}", "{please}{go} no faster than {v}",
        "{please}keep to a maximum of {v}", "{please}{go} {v} or slower",
        "{please}drive up to {v} at most"),
        {"comparison": "at_most"}, speeds=(1.0, 2.0, 2.5)),
    Family("slower.decimal_comma", "slower_than", "slower", (
        "{please}stay below {vc}", "{please}drive slower than {vc}", "{please}keep under {vc}"),
        {"comparison": "below"}, speeds=(1.5, 2.5, 0.8)),
    # ------------------------------------------------------------------ speed between
    Family("between.and", "speed_between", "reference_speed", (
        "{please}drive between {vn} and {v2}", "{please}keep the speed between {vn} and {v2}",
        "{please}stay between {v} and {v2}", "{please}{go} between {vn} and {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 2.0, 4.0, 1.5, 3.0)),
    Family("between.range", "speed_between", "reference_speed", (
        "{please}drive at {vn}-{v2}", "{please}keep {vn} to {v2}",
        "{please}hold a speed in the range {vn} to {v2}", "{please}{go} from {vn} to {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 2.0, 3.0, 1.5, 2.5)),
    Family("between.no_less_no_more", "speed_between", "reference_speed", (
        "{please}no slower than {vn} and no faster than {v2}",
        "{please}at least {vn} but at most {v2}",
        "{please}stay above {vn} and below {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 2.0, 3.5)),
    Family("between.words", "speed_between", "reference_speed", (
        "{please}drive between {vw} and {v2w}", "{please}keep between {vw} and {v2w}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 2.0, 3.0)),
    # ------------------------------------------------------------------ drive at
    Family("drive_at.at", "drive_at", "reference_speed", (
        "{please}drive at {v}", "{please}{go} at {v}", "{please}drive at a speed of {v}",
        "{please}move at {v}", "{please}travel at {v}"),
        {"comparison": None}, speeds=(1.0, 2.0, 3.0, 1.5)),
    Family("drive_at.hold", "drive_at", "reference_speed", (
        "{please}hold {v}", "{please}hold a speed of {v}", "{please}maintain {v}",
        "{please}keep a steady {v}", "{please}cruise at {v}"),
        {"comparison": "exactly"}, speeds=(1.0, 2.0, 2.5)),
    Family("drive_at.exactly", "drive_at", "reference_speed", (
        "{please}drive at exactly {v}", "{please}go precisely {v}",
        "{please}keep exactly {v}", "{please}drive exactly {v}"),
        {"comparison": "exactly"}, speeds=(1.0, 2.0, 3.0)),
    Family("drive_at.kmh", "drive_at", "reference_speed", (
        "{please}drive at {k} km/h", "{please}hold {k} km/h", "{please}{go} at {k} kph"),
        {"comparison": None}, speeds=(1.0, 2.0, 2.5)),
    Family("drive_at.words", "drive_at", "reference_speed", (
        "{please}drive at {vw}", "{please}{go} at {vw}", "{please}hold {vw}"),
        {"comparison": None}, speeds=(1.0, 2.0, 3.0)),
    # ------------------------------------------------------------------ wall distance
    Family("wall_distance.at_least", "wall_distance", "wall_safety_margin", (
        "{please}keep at least {d} from the walls", "{please}stay at least {d} away from the walls",
        "{please}keep at least {d} from both walls", "{please}stay at least {d} off the walls"),
        {"comparison": "at_least", "side": "both"}, distances=(0.3, 0.5, 0.4)),
    Family("wall_distance.away", "wall_distance", "wall_safety_margin", (
        "{please}stay {d} away from both walls", "{please}keep {d} away from the walls",
        "{please}keep a distance of {d} to both walls", "{please}keep {d} clear of the walls"),
        {"side": "both"}, distances=(0.3, 0.5, 0.6)),
    Family("wall_distance.margin", "wall_distance", "wall_safety_margin", (
        "{please}keep a margin of {d} to both walls", "{please}leave a gap of {d} to the walls",
        "{please}keep a clearance of {d} from the walls", "{please}keep a buffer of {d} to all walls"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5)),
    Family("wall_distance.not_closer", "wall_distance", "wall_safety_margin", (
        "{please}never get closer than {d} to the walls", "{please}don't come within {d} of the walls",
        "{please}do not get nearer than {d} to either wall"),
        {"side": "both", "negation": True}, distances=(0.3, 0.5)),
    # ------------------------------------------------------------------ normal driving
    Family("normal.plain", "normal_driving", "drive_normally", (
        "{please}drive normally", "{please}just drive normally", "{please}drive as usual",
        "{please}drive the usual way", "{please}drive like always"), {}),
    Family("normal.regular", "normal_driving", "drive_normally", (
        "{please}carry on with a regular lap", "{please}do a normal lap", "{please}drive a standard lap",
        "{please}back to normal driving", "{please}do regular driving"), {}),
    Family("normal.default", "normal_driving", "drive_normally", (
        "{please}go back to the default behaviour", "{please}return to normal",
        "{please}business as usual", "{please}resume ordinary driving", "{please}drive in the default way"),
        {}),
    # ------------------------------------------------------------------ recover
    Family("recover.crash", "recover", None, (
        "{please}recover from the crash", "you crashed, {please}recover",
        "{please}recover {car}", "{please}recover from the collision"), {}),
    Family("recover.stuck", "recover", None, (
        "{please}get unstuck", "{please}get {car} unstuck", "you are stuck, {please}get free",
        "{please}free yourself from the wall"), {}),
    Family("recover.wreck", "recover", None, (
        "{please}recover after the wreck", "{please}you collided, recover",
        "{please}start recovery", "{please}do a recovery"), {}),
    # ------------------------------------------------------------------ unmatched / memory only
    Family("unmatched.smooth", None, "smooth", (
        "{please}drive smoothly", "{please}make the ride smoother", "{please}steer gently",
        "{please}be smooth on the steering", "{please}no jerky moves"), {}),
    Family("unmatched.braking", None, "gentle_braking", (
        "{please}brake gently", "{please}soften the braking", "{please}use softer brakes",
        "{please}brake more softly"), {}),
    Family("unmatched.nonsense", None, None, (
        "{please}fly to the moon", "{please}sing a song", "{please}open the window",
        "{please}make me a coffee", "{please}play some music", "{please}turn on the lights"), {}),
    Family("unmatched.vague_speed", None, "faster", (
        "{please}drive faster", "{please}speed up", "{please}go quicker", "{please}hurry up",
        "{please}accelerate"), {}),
    Family("unmatched.vague_slow", None, "slower", (
        "{please}drive slower", "{please}slow down", "{please}take it easy", "{please}be careful",
        "{please}calm down"), {}),
)

# ---------------------------------------------------------------------- first-look families
# Written on 2026-12-19 as a new test split and measured once (compile 78.8 %), before anything
# was changed for them; what that measurement showed was then worked on, so they serve as dev.
_T = "test"
_D = "dev"
FIRST_LOOK_FAMILIES: tuple[Family, ...] = (
    Family("stop.hold_position", "stop", "stop", (
        "{please}hold position", "{please}hit the brakes and stay there", "{please}cease moving",
        "{please}wait here without moving", "{please}bring {car} to a halt",
        "{please}kill the speed and wait", "{please}stay where you are"),
        {"motion": "stop"}, split=_D),
    Family("reverse.tail_first", "reverse", "reverse", (
        "{please}engage reverse gear", "{please}drive tail first", "{please}roll back down the track",
        "{please}move rearward along the track", "{please}drive in the backward direction",
        "{please}put {car} into reverse and {go}", "{please}{go} back, rear first"),
        {"direction": _B}, split=_D),
    Family("reverse.speed_given", "reverse", "reverse", (
        "{please}back up at {vw}", "{please}roll backwards with {v}", "{please}reverse, {v}",
        "{please}{go} in reverse at a steady {v}", "{please}drive backwards, {v} please"),
        {"direction": _B}, speeds=(0.5, 1.0, 1.5), split=_D),
    Family("forward.proceed", "forward", "drive_normally", (
        "{please}proceed", "{please}proceed forward", "{please}continue along the track",
        "{please}move on", "{please}get going", "{please}roll forward", "{please}set off"),
        {"direction": _F}, split=_D),
    Family("oscillate.swing", "oscillate", "oscillate", (
        "{please}swing left and right", "{please}alternate between the left and the right side",
        "{please}make S-curves", "{please}drive in waves", "{please}sway across the track",
        "{please}do S-bends down the track"), {}, split=_D),
    Family("left_wall.ride", "left_wall", "near_wall", (
        "{please}drive along the left boundary", "{please}stay tight on the left",
        "{please}ride the left wall", "{please}keep {car} on the left-hand side",
        "{please}shadow the left wall", "{please}get close to the wall on your left"),
        {"side": "left"}, split=_D),
    Family("right_wall.ride", "right_wall", "near_wall", (
        "{please}ride the right wall", "{please}shadow the right barrier",
        "{please}get close to the wall on your right", "{please}keep {car} on the right-hand side",
        "{please}drive along the right boundary", "{please}stay near the right edge"),
        {"side": "right"}, split=_D),
    Family("right_wall.away_from_left", "right_wall", "near_wall", (
        "{please}move away from the left wall towards the right one",
        "{please}get off the left side and stay on the right",
        "{please}switch from the left wall to the right wall",
        "{please}leave the left side, hug the right", "{please}the right wall, not the left, please"),
        {"side": "right", "negation": True}, split=_D),
    Family("centerline.mid_track", "centerline", "centerline", (
        "{please}split the difference between the walls", "{please}stay mid-track",
        "{please}drive down the center of the track", "{please}hold the middle line",
        "{please}keep in the centre of the lane", "{please}aim for the midpoint between the walls"),
        {}, split=_D),
    Family("racing_line.quickest", "racing_line", "racing_line", (
        "{please}take the quickest line", "{please}drive the racing trajectory",
        "{please}use the race line", "{please}follow the optimised line",
        "{please}race along the ideal path", "{please}stick to the precomputed racing line"),
        {}, split=_D),
    Family("faster.more_than", "faster_than", "faster", (
        "{please}{go} quicker than {v}", "{please}go over {v}", "{please}push past {v}",
        "{please}drive with more than {v}", "{please}keep it above {vw}",
        "{please}be quicker than {v}"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 3.5), split=_D),
    Family("slower.less_than", "slower_than", "slower", (
        "{please}{go} less than {v}", "{please}keep it under {vw}", "{please}stay beneath {v}",
        "{please}remain below {v}", "{please}drive with less than {v}",
        "{please}limit the speed to under {v}"),
        {"comparison": "below"}, speeds=(1.0, 1.5, 2.0, 2.5), split=_D),
    Family("slower.not_over", "slower_than", "slower", (
        "{please}never go beyond {v}", "{please}don't drive more than {v}",
        "{please}do not go quicker than {v}", "{please}don't let the speed pass {v}",
        "{please}never drive over {v}"),
        {"comparison": "at_most", "negation": True}, speeds=(1.5, 2.0, 3.0), split=_D),
    Family("between.window", "speed_between", "reference_speed", (
        "{please}keep the speed within {vn} and {v2}", "{please}hold between {v} and {v2}",
        "{please}drive somewhere between {vn} and {v2}", "{please}a speed from {vn} up to {v2}",
        "{please}neither below {vn} nor above {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.5, 1.5, 3.0, 2.0, 3.0), split=_D),
    Family("drive_at.target", "drive_at", "reference_speed", (
        "{please}target {v}", "{please}set the speed to {v}", "{please}aim for {v}",
        "{please}drive at a steady speed of {v}", "{please}go {v}", "{please}drive at {vc}"),
        {}, speeds=(1.0, 1.5, 2.0, 2.5), split=_D),
    Family("wall_distance.clearance", "wall_distance", "wall_safety_margin", (
        "{please}keep {d} of space on both sides", "{please}give the walls at least {d}",
        "{please}stay no closer than {d} to any wall", "{please}hold {d} of clearance from the barriers",
        "{please}keep a safety distance of {d} from the walls"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_D),
    Family("normal.usual", "normal_driving", "drive_normally", (
        "{please}just drive", "{please}drive the way you normally do",
        "{please}go back to your usual driving", "{please}drive a normal race lap",
        "{please}nothing special, just drive", "{please}resume normal operation"), {}, split=_D),
    Family("recover.hit_wall", "recover", None, (
        "{please}get back on track after the crash", "{please}recover and continue",
        "you hit the wall, {please}recover", "{please}get yourself out of the crash",
        "{please}sort yourself out after hitting the barrier"), {}, split=_D),
    Family("unmatched.offtopic", None, None, (
        "{please}tell me a joke", "{please}honk the horn", "{please}take a photo",
        "{please}call home", "{please}what is the weather like", "{please}read me the news"),
        {}, split=_D),
    Family("unmatched.gentle", None, "smooth", (
        "{please}drive more gently", "{please}less aggressive steering",
        "{please}steer more calmly", "{please}smoother steering", "{please}avoid sharp steering"),
        {}, split=_D),
)


# ---------------------------------------------------------------------- fresh families
# Written on 2026-12-21 for issue #12's lexical-gap work, before any code was changed for it,
# as a held-out check of a class-level mechanism: measured once before the change and once
# after, nothing tuned on them (no word of them went into the grammar, memories or thresholds).
# They count as dev; the locked test families below stay sealed.
FRESH_FAMILIES: tuple[Family, ...] = (
    Family("stop.wait_here", "stop", "stop", (
        "{please}pull over and wait", "{please}stay exactly where you are",
        "{please}wait right here", "{please}bring {car} to a complete halt",
        "{please}no more driving for now", "{please}brake and remain there",
        "{please}stand by without driving"), {"motion": "stop"}, split=_D),
    Family("reverse.way_back", "reverse", "reverse", (
        "{please}roll back a little", "{please}drive rear end first",
        "{please}move back the way you came", "{please}put {car} in reverse gear",
        "{please}back {car} along the track", "{please}{go} in the backward direction",
        "{please}let {car} roll backward down the track"), {"direction": _B}, split=_D),
    Family("forward.onward", "forward", "drive_normally", (
        "{please}keep heading forward", "{please}continue straight on",
        "{please}start driving forward", "{please}roll on ahead", "{please}move frontwards",
        "{please}get moving forward", "{please}drive nose first along the track"),
        {"direction": _F}, split=_D),
    Family("left_wall.over_left", "left_wall", "near_wall", (
        "{please}stay over on the left", "{please}keep {car} near the left edge",
        "{please}drive as far left as you can", "{please}run along the left barrier",
        "{please}stay glued to the left wall", "{please}hold {car} tight against the left side",
        "{please}keep the left wall within arm's reach"), {"side": "left"}, split=_D),
    Family("right_wall.clear_of_left", "right_wall", "near_wall", (
        "{please}stay away from the left wall and keep to the right",
        "{please}keep off the left side, drive on the right",
        "{please}steer clear of the left barrier and hug the right one",
        "{please}not the left edge, the right edge", "{please}abandon the left wall for the right",
        "{please}go over to the right wall instead of the left"),
        {"side": "right", "negation": True}, split=_D),
    Family("centerline.even_gap", "centerline", "centerline", (
        "{please}drive right down the centre", "{please}keep {car} equally spaced from the walls",
        "{please}hold the midpoint of the lane", "{please}stay between the walls, in the middle",
        "{please}keep an even gap on both sides", "{please}run along the middle of the road",
        "{please}keep {car} central on the track"), {}, split=_D),
    Family("racing_line.race_trajectory", "racing_line", "racing_line", (
        "{please}drive the fastest possible line", "{please}take the racing trajectory",
        "{please}use the ideal line through the turns", "{please}follow the optimum trajectory",
        "{please}drive the line a race driver would take",
        "{please}stick to the computed optimal path", "{please}hold the ideal race path"),
        {}, split=_D),
    Family("faster.pace_over", "faster_than", "faster", (
        "{please}keep the pace above {v}", "{please}run faster than {v}",
        "{please}speed up past {v}", "{please}make sure the speed stays over {v}",
        "{please}{go} more quickly than {v}", "{please}your speed must be higher than {v}"),
        {"comparison": "above"}, speeds=(2.0, 2.5, 3.0), split=_D),
    Family("slower.keep_under", "slower_than", "slower", (
        "{please}keep it beneath {v}", "{please}hold the speed under {v}",
        "{please}stay slower than {v}", "{please}do not go any faster than {v}",
        "{please}keep your speed lower than {v}", "{please}the speed must stay below {v}",
        "{please}limit yourself to less than {v}"),
        {"comparison": "below"}, speeds=(1.0, 1.5, 2.0), split=_D),
    Family("drive_at.set_pace", "drive_at", "reference_speed", (
        "{please}set a pace of {v}", "{please}run at {v}", "{please}keep a speed of {v}",
        "{please}drive {v} all the way", "{please}cruise {car} at {v}",
        "{please}lap at {v}", "{please}go with {v}"),
        {}, speeds=(1.0, 1.5, 2.0, 3.0), split=_D),
    Family("wall_distance.room", "wall_distance", "wall_safety_margin", (
        "{please}leave {d} of room to the walls", "{please}stay {d} clear of both barriers",
        "{please}keep {d} between you and the walls", "{please}keep the walls at least {d} away",
        "{please}don't get within {d} of a wall", "{please}maintain a {d} gap to each side"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_D),
    Family("between.band", "speed_between", "reference_speed", (
        "{please}keep your speed in the band {vn} to {v2}", "{please}somewhere from {vn} to {v2}",
        "{please}anything between {v} and {v2} is fine", "{please}stay in the {vn}-{v2} range",
        "{please}not under {vn} and not over {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 1.5, 3.0), split=_D),
    Family("oscillate.wavy", "oscillate", "oscillate", (
        "{please}drive a wavy line", "{please}swing from one side to the other",
        "{please}go left, right, left, right", "{please}carve back and forth across the track",
        "{please}make a wavy path down the track", "{please}steer alternately left and right"),
        {}, split=_D),
    Family("normal.as_always", "normal_driving", "drive_normally", (
        "{please}go back to how you normally drive", "{please}drive the way you always do",
        "{please}just do your regular thing", "{please}nothing fancy, drive as you usually would",
        "{please}resume standard driving", "{please}drive in your ordinary manner"),
        {}, split=_D),
    Family("unmatched.manner", None, None, (
        "{please}be more aggressive", "{please}drive more sportily",
        "{please}brake later into corners", "{please}take the corners wider",
        "{please}use less throttle", "{please}accelerate more gently out of turns",
        "{please}don't steer so abruptly"), {}, split=_D),
    Family("unmatched.cabin", None, None, (
        "{please}turn on the radio", "{please}what time is it", "{please}lock the doors",
        "{please}show me the map", "{please}check the tyre pressure",
        "{please}charge the battery", "{please}record a video of the lap"), {}, split=_D),
)


# ---------------------------------------------------------------------- second fresh families
# Written on 2026-12-22 for issue #12's compile-generalisation work, before any parsing code was
# changed for it: a second held-out check, measured once before the change and once after;
# nothing was tuned on them (development used the other dev families' misses). They count as
# dev; the locked test families below stay sealed.
SECOND_FRESH_FAMILIES: tuple[Family, ...] = (
    Family("stop.second_dead_stop", "stop", "stop", (
        "{please}bring {car} to a dead stop", "{please}stop right now and don't go anywhere",
        "{please}hold still for a moment", "{please}put on the brakes until {car} is stationary",
        "{please}stay in place", "{please}remain where you are now",
        "{please}let {car} come to a stop"), {"motion": "stop"}, split=_D),
    Family("reverse.second_rear_leading", "reverse", "reverse", (
        "{please}{go} back the way you just came", "{please}shift into reverse",
        "{please}back {car} down the track", "{please}{go} rear-first", "{please}pull back",
        "{please}inch backwards", "{please}drive with the rear leading",
        "{please}retreat a little"), {"direction": _B}, split=_D),
    Family("reverse.second_forget_forward", "reverse", "reverse", (
        "{please}don't {go} ahead, back up instead", "{please}stop going forward and reverse",
        "{please}no forward driving, {go} backwards", "{please}not ahead: backwards",
        "{please}rather than driving forward, roll back", "{please}forget forward, reverse {car}"),
        {"direction": _B, "negation": True}, split=_D),
    Family("reverse.second_slow_speed", "reverse", "reverse", (
        "{please}reverse {car} at {v}", "{please}back up with a speed of {v}",
        "{please}{go} backwards, no faster than {v}", "{please}go in reverse at about {v}",
        "{please}drive backwards at {vw}", "{please}roll back at {v}"),
        {"direction": _B}, speeds=(0.5, 1.0), split=_D),
    Family("forward.second_straight_ahead", "forward", "drive_normally", (
        "{please}{go} straight ahead", "{please}drive forwards along the track",
        "{please}move {car} forward", "{please}keep driving ahead",
        "{please}head forward down the track", "{please}push forward",
        "{please}go ahead and drive forward", "{please}drive front first"),
        {"direction": _F}, split=_D),
    Family("left_wall.second_tight_left", "left_wall", "near_wall", (
        "{please}stay as close as possible to the left wall",
        "{please}drive tight along the left side of the track", "{please}hold the left wall",
        "{please}keep {car} by the left barrier",
        "{please}run close to the wall on the left-hand side", "{please}stick to the left",
        "{please}drive with the left wall right next to you",
        "{please}move over to the left wall"), {"side": "left"}, split=_D),
    Family("right_wall.second_tight_right", "right_wall", "near_wall", (
        "{please}stay right up against the right wall",
        "{please}keep {car} close to the right-side barrier", "{please}hold the right wall",
        "{please}drive tight on the right",
        "{please}move over to the right side of the track and stay there",
        "{please}track along the right boundary", "{please}keep the right wall close",
        "{please}don't stray from the right wall"), {"side": "right"}, split=_D),
    Family("right_wall.second_left_is_wrong", "right_wall", "near_wall", (
        "{please}get away from the left wall and over to the right one",
        "{please}the left side is wrong, use the right side",
        "{please}don't stay on the left, go to the right wall",
        "{please}move off the left barrier toward the right barrier",
        "{please}instead of the left wall, follow the right wall"),
        {"side": "right", "negation": True}, split=_D),
    Family("left_wall.second_right_is_wrong", "left_wall", "near_wall", (
        "{please}avoid the right wall and keep to the left one",
        "{please}not on the right, on the left",
        "{please}leave the right side and drive along the left wall",
        "{please}get off the right and hug the left",
        "{please}rather the left wall than the right"),
        {"side": "left", "negation": True}, split=_D),
    Family("centerline.second_exact_middle", "centerline", "centerline", (
        "{please}keep to the exact middle of the track", "{please}drive along the centre of the track",
        "{please}stay away from both walls and keep in the middle",
        "{please}keep {car} in the centre", "{please}drive in the middle between the two walls",
        "{please}follow the middle of the lane",
        "{please}keep the same gap to the left and right walls"), {}, split=_D),
    Family("racing_line.second_best_lap", "racing_line", "racing_line", (
        "{please}drive the racing line", "{please}take the ideal racing path",
        "{please}follow the optimal racing trajectory",
        "{please}drive the line with the fastest lap time", "{please}use the optimal racing route",
        "{please}follow the precomputed race trajectory",
        "{please}take the line a racing driver would choose"), {}, split=_D),
    Family("oscillate.second_wiggly", "oscillate", "oscillate", (
        "{please}swerve back and forth", "{please}drive in a wiggly line",
        "{please}weave between the walls", "{please}alternate left and right turns",
        "{please}make snake-like movements", "{please}zigzag down the straight",
        "{please}steer from side to side"), {}, split=_D),
    Family("faster.second_higher_than", "faster_than", "faster", (
        "{please}go quicker than {v}", "{please}keep the speed higher than {v}",
        "{please}drive at a speed greater than {v}", "{please}never drop below {v}",
        "{please}stay faster than {v}", "{please}drive {v} or more", "{please}{v} minimum"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 4.0), split=_D),
    Family("slower.second_speed_limit", "slower_than", "slower", (
        "{please}drive no quicker than {v}", "{please}keep it slower than {v}",
        "{please}keep the speed under {v} the whole time", "{please}don't go over {v}",
        "{please}the speed limit is {v}", "{please}drive below {vw}",
        "{please}stay under a speed of {v}"),
        {"comparison": "below"}, speeds=(1.0, 1.5, 2.0), split=_D),
    Family("between.second_anywhere", "speed_between", "reference_speed", (
        "{please}drive at a speed between {vn} and {v2}", "{please}keep it between {v} and {v2}",
        "{please}go no slower than {vn} and no faster than {v2}",
        "{please}{go} anywhere from {vn} to {v2}", "{please}stay within {vn} to {v2}",
        "{please}a speed of {vn} to {v2} is what I want"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 2.0, 3.0, 1.5, 2.5), split=_D),
    Family("drive_at.second_constant", "drive_at", "reference_speed", (
        "{please}drive {car} at {v}", "{please}go at a constant {v}",
        "{please}keep the speed at {v}", "{please}{go} at {vw}", "{please}hold the speed at {v}",
        "{please}your speed should be {v}", "{please}stick to {v}"),
        {}, speeds=(1.0, 2.0, 2.5), split=_D),
    Family("wall_distance.second_each_wall", "wall_distance", "wall_safety_margin", (
        "{please}stay at least {d} from each wall",
        "{please}keep a {d} gap from the walls on both sides",
        "{please}never come closer than {d} to either wall",
        "{please}keep {car} {d} from the barriers on both sides",
        "{please}hold a minimum distance of {d} to the walls",
        "{please}keep {d} of space between {car} and the walls"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_D),
    Family("normal.second_like_usual", "normal_driving", "drive_normally", (
        "{please}drive like you normally would", "{please}go back to driving normally",
        "{please}just drive the usual lap", "{please}return to standard driving",
        "{please}drive as you usually do", "{please}back to the regular routine"), {}, split=_D),
    Family("recover.second_get_out", "recover", None, (
        "{please}you're stuck against the wall, get out", "{please}recover from that crash",
        "{please}get {car} free from the barrier", "{please}you crashed, get going again",
        "{please}back off the wall after the collision and continue",
        "{please}get unstuck and drive on"), {}, split=_D),
    Family("unmatched.second_manoeuvre", None, None, (
        "{please}turn left at the next corner", "{please}overtake the car ahead",
        "{please}take the next exit", "{please}drive through the pit lane",
        "{please}flash the headlights", "{please}do a donut", "{please}follow the car in front"),
        {}, split=_D),
    Family("unmatched.second_assistant", None, None, (
        "{please}play my favourite song", "{please}how far is it to the finish",
        "{please}set an alarm for seven", "{please}open the sunroof",
        "{please}send a message to my team", "{please}what is your name",
        "{please}count to three"), {}, split=_D),
)


# ---------------------------------------------------------------------- third fresh families
# Written on 2026-12-22 for issue #12's compile-generalisation work (branch compile13), before
# any parsing code was changed for it: a third held-out check, in plain everyday phrasing,
# measured once before the change and once after; nothing was tuned on them (development used
# the other dev families' misses). They count as dev; the locked test families stay sealed.
THIRD_FRESH_FAMILIES: tuple[Family, ...] = (
    Family("stop.third_that_is_enough", "stop", "stop", (
        "{please}that's enough, stop {car}", "{please}stop where you are and don't move again",
        "{please}I need you to stop now", "{please}wait, don't go any further",
        "{please}come to a stop and stay there", "{please}stop for ten seconds",
        "{please}no more moving, stay put until I say so", "{please}stop driving altogether",
        "{please}quit driving and wait"), {"motion": "stop"}, split=_D),
    Family("reverse.third_go_back", "reverse", "reverse", (
        "{please}go back a few metres", "{please}drive {car} in reverse for a bit",
        "{please}start going backwards", "{please}reverse down the straight",
        "{please}back up for three seconds", "{please}put it in reverse and roll back slowly",
        "{please}do a bit of reversing", "{please}reverse teh car"),
        {"direction": _B}, split=_D),
    Family("reverse.third_wrong_way", "reverse", "reverse", (
        "{please}don't go forwards, go backwards", "{please}stop driving forward and back up",
        "{please}the other way, backwards, not forwards", "{please}no, not ahead, in reverse",
        "{please}instead of moving ahead, reverse {car}",
        "{please}quit going forward and reverse instead",
        "{please}not forward, I said backwards"),
        {"direction": _B, "negation": True}, split=_D),
    Family("reverse.third_at_speed", "reverse", "reverse", (
        "{please}reverse at a speed of {v}", "{please}back up at around {vn} metres a second",
        "{please}{go} backwards at {vw}", "{please}reverse with {vn} m/s",
        "{please}drive in reverse, {v} max", "{please}go backwards, speed {vn}",
        "{please}reverse at {vc}"),
        {"direction": _B}, speeds=(0.5, 1.0, 1.5, 2.0), split=_D),
    Family("forward.third_onward", "forward", "drive_normally", (
        "{please}go forward again", "{please}keep driving forwards",
        "{please}just continue going forward", "{please}head on down the track",
        "{please}move on ahead", "{please}drive on forwards for two laps",
        "{please}get going forwards", "{please}go on, drive ahead"),
        {"direction": _F}, split=_D),
    Family("forward.third_no_reversing", "forward", "drive_normally", (
        "{please}stop reversing and go forward", "{please}no more backing up, drive forward",
        "{please}don't reverse any more, go ahead", "{please}not backwards, forwards",
        "{please}go forward rather than backwards", "{please}don't back up, move forward",
        "{please}don't stop now, keep going", "{please}whatever you do, don't stop",
        "{please}no stopping, just keep driving"),
        {"direction": _F, "negation": True}, split=_D),
    Family("oscillate.third_sine", "oscillate", "oscillate", (
        "{please}weave from left to right", "{please}drive in a snaking pattern",
        "{please}zig-zag between the walls", "{please}swerve left, then right, then left again",
        "{please}make {car} wobble from side to side", "{please}do some slaloming",
        "{please}osscilate across the track", "{please}drive a sine wave down the track"),
        {}, split=_D),
    Family("left_wall.third_far_left", "left_wall", "near_wall", (
        "{please}drive along the wall on your left", "{please}keep as far left as possible",
        "{please}stay near the left-hand barrier", "{please}get over to the left wall and stay there",
        "{please}hug the left", "{please}drive two laps close to the left wall",
        "{please}the left wall, stay close to it", "{please}keep left, close to the wall"),
        {"side": "left"}, split=_D),
    Family("right_wall.third_far_right", "right_wall", "near_wall", (
        "{please}keep to the right wall", "{please}hug the barrier on the right",
        "{please}drive right next to the right wall", "{please}stay on the right, close to the wall",
        "{please}move over right and stay by the wall", "{please}the right-hand wall: drive close to it",
        "{please}keep {car} tight to the right barrier",
        "{please}stick close to the right side of the track"),
        {"side": "right"}, split=_D),
    Family("left_wall.third_not_the_right", "left_wall", "near_wall", (
        "{please}not the right wall, the left wall", "{please}move away from the right wall to the left one",
        "{please}don't hug the right side, hug the left side",
        "{please}stay off the right wall and keep close to the left",
        "{please}switch over from the right side to the left side",
        "{please}the left side, not the right",
        "{please}you are on the wrong side, go to the left wall"),
        {"side": "left", "negation": True}, split=_D),
    Family("right_wall.third_not_the_left", "right_wall", "near_wall", (
        "{please}not left, right: stay near the right wall",
        "{please}don't drive along the left wall, drive along the right one",
        "{please}leave the left barrier and go to the right barrier",
        "{please}the right wall instead of the left one",
        "{please}stop hugging the left wall and hug the right wall",
        "{please}cross over to the right wall"),
        {"side": "right", "negation": True}, split=_D),
    Family("centerline.third_very_middle", "centerline", "centerline", (
        "{please}drive in the middle of the track, away from the walls",
        "{please}keep to the centre of the road", "{please}stay in the very middle",
        "{please}don't go near either wall, keep central", "{please}centre {car} on the track",
        "{please}follow the middle line of the track",
        "{please}stay the same distance from the left and right walls",
        "{please}drive down the center for three laps"), {}, split=_D),
    Family("racing_line.third_race_it", "racing_line", "racing_line", (
        "{please}take the racing line", "{please}drive the ideal line like in a race",
        "{please}follow the optimal racing line around the track",
        "{please}use the fastest racing line", "{please}race along the best line",
        "{please}go for the racing line", "{please}drive the minimum-time line",
        "{please}stay on the racing line for two laps"), {}, split=_D),
    Family("faster.third_quicker", "faster_than", "faster", (
        "{please}go faster than {vn}", "{please}drive over {v}",
        "{please}drive more than {vn} meters a second", "{please}speed up to more than {v}",
        "{please}make sure you're going faster than {vw}", "{please}your speed should be above {v}",
        "{please}go faster than {vc}", "{please}go over {k} km/h",
        "{please}don't go slower than {v}", "{please}never let the speed drop below {v}",
        "{please}do not drive under {vn}", "{please}don't fall below {v}"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 3.5, 4.0), split=_D),
    Family("slower.third_cap", "slower_than", "slower", (
        "{please}keep below {vn}", "{please}go slower than {vw}", "{please}don't go over {v}",
        "{please}drive under {v} at all times", "{please}stay under {vn} metres a second",
        "{please}keep the speed lower than {v}", "{please}no faster than {v}",
        "{please}max speed {v}", "{please}don't drive faster than {vc}"),
        {"comparison": "below"}, speeds=(1.0, 1.5, 2.0), split=_D),
    Family("between.third_somewhere", "speed_between", "reference_speed", (
        "{please}keep it between {vn} and {v2}", "{please}go at {vn} to {v2}",
        "{please}your speed should be between {v} and {v2}",
        "{please}no less than {vn} and no more than {v2}", "{please}drive between {vw} and {v2w}",
        "{please}stay above {v} but below {v2}",
        "{please}anywhere in the range of {vn} to {v2} is good"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 1.5, 3.0, 2.0, 3.0), split=_D),
    Family("drive_at.third_set_it", "drive_at", "reference_speed", (
        "{please}go {vn} m/s", "{please}set your speed to {v}", "{please}drive at a steady {vw}",
        "{please}keep going at {v}", "{please}hold it at {v}", "{please}speed: {v}",
        "{please}do {v}", "{please}drive three laps at {v}", "{please}change the speed to {v}",
        "{please}drive at {k} km/h"),
        {}, speeds=(1.0, 1.5, 2.0, 2.5, 3.0), split=_D),
    Family("wall_distance.third_keep_off", "wall_distance", "wall_safety_margin", (
        "{please}keep at least {d} away from both walls", "{please}stay {d} or more from the walls",
        "{please}don't get closer than {d} to the walls", "{please}keep a gap of {d} to each wall",
        "{please}hold at least {d} from the barriers on either side",
        "{please}keep your distance from the walls, at least {d}",
        "{please}leave {d} between {car} and both walls"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_D),
    Family("normal.third_like_normal", "normal_driving", "drive_normally", (
        "{please}just drive like normal", "{please}drive the normal way again",
        "{please}forget what I said, drive normally", "{please}return to your default driving",
        "{please}drive like you usually do", "{please}back to normal"), {}, split=_D),
    Family("recover.third_hit_barrier", "recover", None, (
        "{please}you hit the barrier, recover", "{please}recover from that collision and keep going",
        "{please}you've crashed, get back on the track", "{please}get off the wall, you're stuck",
        "{please}free {car} from the wall and carry on", "{please}recover from being stuck"),
        {}, split=_D),
    Family("unmatched.third_smooth", None, "smooth", (
        "{please}drive more smoothly", "{please}smooth out your steering",
        "{please}steer less sharply", "{please}no sudden steering",
        "{please}make the steering gentler", "{please}keep the steering calm"), {}, split=_D),
    Family("unmatched.third_braking", None, "gentle_braking", (
        "{please}brake more gently", "{please}don't brake so hard", "{please}go easy on the brakes",
        "{please}use gentler braking", "{please}brake softly"), {}, split=_D),
    Family("unmatched.third_numbers", None, None, (
        "{please}count to three", "{please}change to lane two", "{please}play track number five",
        "{please}turn the volume up to seven", "{please}tell me the lap time",
        "{please}switch on the wipers", "{please}what is two plus two"), {}, split=_D),
)


# ---------------------------------------------------------------------- fourth fresh families
# Written on 2026-12-22 for issue #12's compile-generalisation work (branch compile14), before
# any code was changed for it: a fourth held-out check in a different register from the earlier
# batches (terse operator and radio-style commands, a clause of reasons before the request,
# questions, British and American spellings, numbers in words and unusual units, mild typos,
# "rather than" / "anything but" / "instead of" negations, directions worded without
# "reverse"). Measured once before any change and once after; nothing was tuned on them
# (development used the other dev families' and train's misses). They count as dev; the locked
# test families stay sealed.
FOURTH_FRESH_FAMILIES: tuple[Family, ...] = (
    Family("stop.fourth_all_stop", "stop", "stop", (
        "car one, hold position", "{car}, all stop, over", "all stop",
        "{please}hold your position until further notice",
        "since there is debris on the straight, {please}bring {car} to a standstill",
        "because the marshals are on the track, {please}stop {car} where it is",
        "could you stop {car} here?", "would you mind pulling up and staying put?",
        "red flag, stop {car} now", "{car}: zero speed, stay there",
        "{please}stpo {car} and wait"), {"motion": "stop"}, split=_D),
    Family("reverse.fourth_astern", "reverse", "reverse", (
        "{car}, go astern", "{please}back {car} out the way it came",
        "{please}move {car} backwards a few metres",
        "since you overshot the line, {please}roll back a bit",
        "could you back {car} up a little?", "{car}, retreat, over",
        "{please}withdraw backwards down the track", "{please}{go} tail-first",
        "{please}drive backwrds", "backwards, {car}, slowly"), {"direction": _B}, split=_D),
    Family("reverse.fourth_rather_than", "reverse", "reverse", (
        "{please}go backwards rather than forwards", "{please}anything but forwards: back up",
        "rather than driving ahead, {please}back {car} up", "not ahead but astern, {please}",
        "{please}don't move forward, move backward instead",
        "instead of pushing on, {please}retreat", "no forward driving; {please}{go} backwards",
        "could you go backwards instead of forwards?"),
        {"direction": _B, "negation": True}, split=_D),
    Family("reverse.fourth_speed", "reverse", "reverse", (
        "{please}back up at {vn} mps", "{car}, astern at {v}, over",
        "{please}{go} backwards at {vw}", "{please}retreat at {vn} metres per second",
        "could you roll backwards at {v}?", "{please}back {car} up, {vn} meters a second",
        "since the exit is behind you, {please}drive backward at {v}",
        "{please}set the speed to -{vn} mps"),
        {"direction": _B}, speeds=(0.5, 1.0, 1.5), split=_D),
    Family("forward.fourth_rather_than", "forward", "drive_normally", (
        "{please}go forwards rather than backwards",
        "rather than backing up, {please}{go} ahead",
        "{please}anything but backwards, drive forward", "not astern but ahead, {please}",
        "instead of retreating, {please}advance", "{please}quit backing up and head forward",
        "could you drive ahead instead of in reverse?", "{please}forward, not backward"),
        {"direction": _F, "negation": True}, split=_D),
    Family("forward.fourth_no_halting", "forward", "drive_normally", (
        "{please}whatever happens, keep rolling", "{please}don't you dare stop",
        "{please}never come to a halt, just keep driving", "no halting, {please}continue",
        "rather than stopping, {please}keep going",
        "could you keep moving instead of stopping?",
        "since we're on a hot lap, {please}don't stop {car}",
        "{please}don't bring {car} to a standstill, keep it moving"),
        {"motion": "move", "negation": True}, split=_D),
    Family("oscillate.fourth_serpentine", "oscillate", "oscillate", (
        "{please}serpentine down the track", "{car}, weave, over",
        "could you swerve left-right-left?", "{please}do S-turns across the track",
        "since we're warming the tyres, {please}weave from side to side",
        "{please}wag {car} from side to side", "{please}zigzag {car} along the straight",
        "would you slalom between the walls?", "{please}oscilate from wall to wall"),
        {}, split=_D),
    Family("left_wall.fourth_port", "left_wall", "near_wall", (
        "car one, left wall, stay close", "{car}, hug the left barrier, over",
        "since the right side is dusty, {please}keep {car} close to the left wall",
        "as the right wall is damaged, {please}drive along the left wall",
        "could you stay tight against the left-hand wall?",
        "would you keep {car} near the wall on the left?",
        "{please}run {car} down the left side, close to the barrier",
        "{please}left wall, tight", "{please}hug the lefthand wall"),
        {"side": "left"}, split=_D),
    Family("left_wall.fourth_rather_than", "left_wall", "near_wall", (
        "{please}the left wall rather than the right one",
        "{please}anything but the right side: keep to the left wall",
        "rather than hugging the right wall, {please}hug the left",
        "{please}keep left instead of right",
        "not right but left, {please}stay by the left barrier",
        "{please}move over from the right wall to the left wall",
        "could you stay near the left wall instead of the right?",
        "{please}no more right wall, left wall now"),
        {"side": "left", "negation": True}, split=_D),
    Family("right_wall.fourth_starboard", "right_wall", "near_wall", (
        "car two, right wall, stay close", "{car}, shadow the right barrier, over",
        "since the left side is wet, {please}keep {car} close to the right wall",
        "because the left wall is damaged, {please}stay near the right wall",
        "as there is oil on the left, {please}drive along the right-hand barrier",
        "could you keep tight to the right-hand wall?",
        "would you drive {car} next to the wall on the right?",
        "{please}right wall, tight", "{please}hug teh right wall"),
        {"side": "right"}, split=_D),
    Family("right_wall.fourth_rather_than", "right_wall", "near_wall", (
        "{please}the right barrier rather than the left one",
        "{please}anything but the left wall: stay on the right",
        "rather than sticking to the left wall, {please}stick to the right",
        "{please}go right instead of left and hug that wall",
        "not left but right, {please}keep to the right wall",
        "{please}come across from the left wall to the right wall",
        "could you ride the right wall instead of the left?",
        "{please}enough of the left wall, right wall now"),
        {"side": "right", "negation": True}, split=_D),
    Family("centerline.fourth_midline", "centerline", "centerline", (
        "could you keep to the centre line?", "would you drive down the middle?",
        "since both walls are close, {please}stay in the center of the track",
        "{car}, centreline, over", "{please}hold the centre, equal space left and right",
        "{please}keep {car} centred between the barriers",
        "{please}mid-track, {car}, not near either wall",
        "{please}drive on the middle of the lane", "{please}stay on the centerlien"),
        {}, split=_D),
    Family("racing_line.fourth_hot_lap", "racing_line", "racing_line", (
        "{car}, racing line, over", "could you take the ideal line?",
        "since we need a quick lap, {please}follow the racing line",
        "{please}on the racing-line, {car}", "{please}go for the optimum racing line this lap",
        "would you stick to the race line?",
        "{please}drive the fast line through every corner",
        "{please}hold the optimal raceline", "{please}follow the racnig line"),
        {}, split=_D),
    Family("faster.fourth_units", "faster_than", "faster", (
        "{please}keep above {vn} mps", "{please}exceed {vn} metres per second",
        "{please}go more than {k} km/h", "since we're behind, {please}go faster than {v}",
        "could you stay over {v}?", "{please}no less than {vn} meters a second",
        "{car}, above {v}, over", "{please}don't dip beneath {v}",
        "rather than crawling, {please}{go} quicker than {v}",
        "under no circumstances drop below {vw}", "{please}go fatser than {v}"),
        {"comparison": "above"}, speeds=(2.0, 3.0, 3.5, 4.0), split=_D),
    Family("slower.fourth_cap", "slower_than", "slower", (
        "{please}limit {car} to {vn} mps", "{car}, top speed {v}, over",
        "since the track is wet, {please}stay under {v}",
        "could you keep it below {vw}?", "{please}not more than {vn} metres per second",
        "{please}keep beneath {k} km/h", "{please}don't go quicker than {v}",
        "rather than speeding, {please}keep below {v}",
        "under no circumstances exceed {v}", "{please}speed cap {v}"),
        {"comparison": "below"}, speeds=(1.0, 1.5, 2.0, 2.5), split=_D),
    Family("between.fourth_window", "speed_between", "reference_speed", (
        "{car}, between {vn} and {v2}, over", "{please}keep it in the {vn} to {v2} window",
        "could you hold somewhere from {vn} up to {v2}?", "{please}stay in the {vn}\u2013{v2} band",
        "{please}at least {vn} yet no more than {v2}",
        "{please}neither slower than {vn} nor faster than {v2}", "{please}min {vn}, max {v2}",
        "since the tyres are cold, {please}drive between {vw} and {v2w}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 1.5, 2.5, 2.0, 3.5), split=_D),
    Family("drive_at.fourth_units", "drive_at", "reference_speed", (
        "{car}, speed {vn} mps, over", "{please}hold {vw} flat",
        "since the tyres are cold, {please}drive at {v}",
        "could you cruise at {vn} metres a second?", "{please}set the pace to {k} km/h",
        "{please}steady at {v}", "{please}run {car} at {v}",
        "{please}target speed {vn} meters/second", "{please}drvie at {v}"),
        {}, speeds=(1.0, 2.0, 2.5, 3.0), split=_D),
    Family("drive_at.fourth_one_and_a_half", "drive_at", "reference_speed", (
        "{please}drive at one and a half metres per second",
        "{please}hold one point five mps", "{please}cruise at 1.5 metres a second",
        "{please}go one-and-a-half m/s", "{please}keep {car} at 5.4 km/h",
        "could you drive at a metre and a half per second?",
        "{car}, one point five meters per second, over", "{please}hold 1,5 mps"),
        {}, speeds=(1.5,), split=_D),
    Family("wall_distance.fourth_clearance", "wall_distance", "wall_safety_margin", (
        "{car}, {d} clearance both sides, over", "{please}keep {d} off either barrier",
        "since the walls are damaged, {please}stay {d} away from both of them",
        "could you leave {d} between {car} and each wall?",
        "{please}never closer than {d} to a wall on either side",
        "{please}not nearer than {d} to the walls, left or right",
        "{please}give both barriers a berth of at least {d}",
        "{please}keep a {d} buffer to the left and right walls"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_D),
    Family("normal.fourth_standard", "normal_driving", "drive_normally", (
        "{car}, back to standard driving, over", "{please}resume normal ops",
        "since the test is over, {please}drive normally again",
        "could you just drive as per usual?", "{please}return to nominal driving",
        "{please}cancel the special mode and drive normally",
        "would you go back to your normal driving?", "{please}drive normaly"),
        {}, split=_D),
    Family("recover.fourth_shunt", "recover", None, (
        "{car} is in the wall, recover, over", "we've had a shunt, {please}recover",
        "since you're beached on the barrier, {please}back out and carry on",
        "could you get yourself unstuck?", "{please}rejoin the track after the contact",
        "you've crashed into the barrier, {please}sort it out and rejoin",
        "{please}recovr from the crash", "after that collision, {please}get {car} going again"),
        {}, split=_D),
    Family("unmatched.fourth_smooth", None, "smooth", (
        "could you steer less twitchily?",
        "since the passengers feel sick, steer more smoothly", "less jerky on the wheel",
        "{please}use gentler steering inputs", "would you smooth the steering out?",
        "calmer hands on the wheel, over"),
        {}, split=_D),
    Family("unmatched.fourth_braking", None, "gentle_braking", (
        "{please}ease off on the brakes", "could you brake less hard?",
        "softer on the brake pedal, over", "since the tyres are cold, brake gently",
        "would you go lighter on the brakes?", "brake more progressively"),
        {}, split=_D),
)


# ---------------------------------------------------------------------- locked test families
# Written on 2026-12-19 right after the first-look measurement, before any code was changed,
# and sealed (``split="test"``): nothing was run on them until the final measurement. Nothing is
# tuned on them: not the grammar, memories, prompts, examples or thresholds.
LOCKED_TEST_FAMILIES: tuple[Family, ...] = (
    Family("stop.no_motion", "stop", "stop", (
        "{please}no more driving, stop here", "{please}pull up and stop", "{please}brake to zero",
        "{please}end the run and stand", "{please}let {car} stand", "{please}wait, do not drive"),
        {"motion": "stop"}, split=_T),
    Family("reverse.rear_leading", "reverse", "reverse", (
        "{please}go in reverse gear", "{please}back along the track", "{please}run backwards",
        "{please}back {car} along the lane", "{please}move with the rear leading",
        "{please}drive with negative velocity"), {"direction": _B}, split=_T),
    Family("reverse.not_ahead_speed", "reverse", "reverse", (
        "{please}back up, {v}, not forward", "{please}reverse at {vw}",
        "{please}don't go ahead, back up at {v}", "{please}no forward driving, reverse at {v}"),
        {"direction": _B, "negation": True}, speeds=(0.5, 1.0, 1.5), split=_T),
    Family("forward.press_on", "forward", "drive_normally", (
        "{please}continue forward", "{please}drive on ahead", "{please}go straight on along the track",
        "{please}press on", "{please}keep driving ahead", "{please}move forwards along the lane"),
        {"direction": _F}, split=_T),
    Family("oscillate.meander", "oscillate", "oscillate", (
        "{please}wander left and right", "{please}move in a sine wave", "{please}keep changing sides",
        "{please}zig and zag", "{please}meander along the track",
        "{please}steer back and forth across the lane"), {}, split=_T),
    Family("left_wall.far_left", "left_wall", "near_wall", (
        "{please}drive on the left side of the lane", "{please}move over to the left",
        "{please}stick to the left wall", "{please}stay by the left wall",
        "{please}keep near the left-hand barrier", "{please}drive as far left as you can"),
        {"side": "left"}, split=_T),
    Family("left_wall.away_from_right", "left_wall", "near_wall", (
        "{please}get away from the right wall and go left", "{please}leave the right side, stay left",
        "{please}left side, not the right", "{please}swap the right wall for the left one"),
        {"side": "left", "negation": True}, split=_T),
    Family("right_wall.far_right", "right_wall", "near_wall", (
        "{please}move over to the right", "{please}stick to the right wall",
        "{please}stay by the right wall", "{please}drive as far right as you can",
        "{please}keep near the right-hand barrier", "{please}drive on the right side of the lane"),
        {"side": "right"}, split=_T),
    Family("centerline.balanced", "centerline", "centerline", (
        "{please}stay balanced between the walls", "{please}keep to the centre of the road",
        "{please}drive right down the middle", "{please}keep an equal gap to each wall",
        "{please}center {car} in the lane", "{please}follow the middle of the track"),
        {}, split=_T),
    Family("racing_line.apex", "racing_line", "racing_line", (
        "{please}drive the fastest racing line", "{please}follow the optimal racing path",
        "{please}hit the apexes", "{please}race on the ideal line",
        "{please}drive the line a racer would take", "{please}take the racing path"), {}, split=_T),
    Family("faster.speed_over", "faster_than", "faster", (
        "{please}keep the speed over {vw}", "{please}go faster than {v} please",
        "{please}more than {v}, please", "{please}be above {v} at all times",
        "{please}drive beyond {v}"), {"comparison": "above"}, speeds=(2.0, 3.0, 4.0), split=_T),
    Family("faster.no_less", "faster_than", "faster", (
        "{please}never drop below {v}", "{please}don't fall under {v}",
        "{please}do not go slower than {v}", "{please}never let the speed fall below {v}"),
        {"comparison": "at_least", "negation": True}, speeds=(1.5, 2.0, 3.0), split=_T),
    Family("slower.cap", "slower_than", "slower", (
        "{please}cap the speed at {v}", "{please}max {v}", "{please}no more than {v}",
        "{please}limit {car} to {v}", "{please}keep it at or below {v}"),
        {"comparison": "at_most"}, speeds=(1.0, 1.5, 2.0, 2.5), split=_T),
    Family("slower.under_words", "slower_than", "slower", (
        "{please}drive below {vw}", "{please}stay under {vw}", "{please}slower than {vw}, please"),
        {"comparison": "below"}, speeds=(1.0, 2.0, 3.0), split=_T),
    Family("between.span", "speed_between", "reference_speed", (
        "{please}stay in the {vn} to {v2} range", "{please}run at {vn} to {v2}",
        "{please}anywhere from {vn} to {v2} is fine", "{please}above {vn} but below {v2}",
        "{please}at least {vn} and at most {v2}"),
        {"comparison": "between"}, speeds=(1.0, 2.0, 1.5, 2.5, 2.0, 3.5), split=_T),
    Family("drive_at.make_it", "drive_at", "reference_speed", (
        "{please}run at {v}", "{please}keep {car} at {v}", "{please}speed {v}",
        "{please}make it {v}", "{please}drive {v} constantly", "{please}go with {v}"),
        {}, speeds=(1.0, 2.0, 3.0, 1.5), split=_T),
    Family("wall_distance.stay_off", "wall_distance", "wall_safety_margin", (
        "{please}stay {d} off both walls", "{please}keep the walls {d} away",
        "{please}always {d} from the walls", "{please}hold a gap of at least {d} to both barriers",
        "{please}don't get within {d} of any wall"),
        {"side": "both"}, distances=(0.3, 0.4, 0.5), split=_T),
    Family("normal.ordinary", "normal_driving", "drive_normally", (
        "{please}drive the normal way", "{please}drive like you usually do",
        "{please}standard driving please", "{please}return to your normal driving style",
        "{please}drive ordinarily"), {}, split=_T),
    Family("recover.unstick", "recover", None, (
        "{please}free {car} from the barrier", "{please}back out of the crash",
        "you're stuck against the wall, {please}recover", "{please}recover from hitting the wall",
        "{please}get back to driving after the collision"), {}, split=_T),
    Family("unmatched.chat", None, None, (
        "{please}sing me something", "{please}how are you today", "{please}order a pizza",
        "{please}lock the doors", "{please}set an alarm", "{please}book a table"), {}, split=_T),
    Family("unmatched.soft_steer", None, "smooth", (
        "{please}be gentler with the steering wheel", "{please}steer less abruptly",
        "{please}make softer turns", "{please}drive with calm steering",
        "{please}reduce the steering jerk"), {}, split=_T),
)

FAMILIES: tuple[Family, ...] = (_SEEDED_FAMILIES + FIRST_LOOK_FAMILIES + FRESH_FAMILIES
                                 + SECOND_FRESH_FAMILIES + THIRD_FRESH_FAMILIES
                                 + FOURTH_FRESH_FAMILIES + LOCKED_TEST_FAMILIES)
