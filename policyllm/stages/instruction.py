"""Slots of a driving instruction, parsed with ``grammars/instruction.lark`` (lark, LALR).

The grammar sorts the words of an instruction into slot words (directions, sides, negations,
comparisons, places such as walls or the racing line, manners such as fast or slow), quantities
with their units, clause breaks and all other words. :func:`parse_slots` then reads the items in
order and returns typed :class:`Slots`:

- a negation ("not", "don't", "instead of", "avoid" ...) applies to the slot words after it up
  to the end of its clause (a punctuation mark, "but", "instead", "then", or an "and" before
  a verb: "quit driving and wait", "avoid the right wall and keep to the left one"); after
  "rather", a plain "than" negates what follows ("rather the left wall than the right");
- a bare "no" as its own clause negates the clause before ("the right wall? No, the left");
  both directions ruled out is a stop ("don't go forward or backward");
- a negation after "why" is a suggestion ("why don't you reverse"); "stop" before a gerund
  the grammar does not read negates it ("stop braking so hard"); a negated stop said of the
  brakes or with a manner word is about how to brake ("don't stop so suddenly"), no request
  to keep moving;
- "stop" right before another slot word negates the rest of its clause ("stop reversing",
  "stop driving forward", "stop hugging the left wall and hug the right one");
- a place the car is told not to leave is meant ("never leave the left wall", "don't stray
  from the centre line");
- a side the car is to move away from is ruled out: "away from / off / clear of / leave the
  left wall" rules out the left side, and so does "from the left ... to the right"; when one
  wall side is ruled out that way and no side is named, the other side is meant ("stay away
  from the left wall": the right one);
- a distance in an instruction naming no place (wall, side, centre, gap) is how far to drive,
  not a distance to keep ("back up two metres"); a motion verb to both sides said together
  is weaving ("steer left and right");
- a negated driving verb with nothing it qualifies is a stop ("don't drive anymore", "never
  go"), and so is a target speed of zero ("set the speed to zero");
- a negated comparison flips ("not faster than 3" is at most 3; "don't exceed 3" too);
- a speed said under a negation, in an instruction with no comparison word, is not a target
  ("not 3 m/s but 2 m/s" asks for 2; "don't let the speed pass 3 m/s" names none);
- numbers come in digits ("4.5", "1,5", "-1") or words ("three", "two point five", "half"),
  with units converted to m/s, m and s; a unit given once for a range applies to both ends
  ("between 2 and 4 m/s"); a number with no unit takes the kind its context names, and in
  an instruction not about driving it is a count ("count to three"); two speeds
  with every comparison word between them are a range ("from 2 up to 3 m/s");
- a bound word decides the comparison over a holding verb in its clause ("hold the speed
  under 2 m/s" is below 2); "either" / "both" under a negation quantify the walls;
- words that only look like slots are read as what they qualify: a side before a plain noun
  ("a left turn") or with a manoeuvre ("turn left then right", "the second right"), a number
  before a noun ("3 laps", "the two walls") or after one ("lane two", "track number five"),
  "right" before a preposition ("right down the
  middle"), "stop" or "reverse" with an object other than the car ("stop the music"), and
  "stay there" once a place is named ("go to the left wall and stay there"), and "ahead" after
  a noun ("the corner ahead", "overtake the car ahead");
- a line noun with a racing qualifier in its clause is the racing line ("the line a race
  driver would take", "the path with the fastest lap time");
- a clause giving a reason ("since the right side is dusty, ...", "... because the left one
  is wet") or a condition with no motion ("if you are near the left wall, ...") describes the
  situation: its words are no slots, numbers or unread words (crash words stay);
- radio and conversation: a sign-off ("..., over"), a call sign ("car two, ..."), an affirming
  "right" ("Right, hug the left wall"; "that's right") and an intensifying one ("stay right by
  the left wall") carry no request; "straight away", "at all", "all the way round" neither;
- "anything but", "under no circumstances", "enough of", "keep / prevent X from", "out of
  reverse", "cancel", "undo" negate what follows;
- typos (a doubled last letter too: "stopp") are corrected only into words the grammar then
  reads as slots, and a real word (the embedding model's word list) only when the correction
  completes a slot phrase.

Numbers used by the decision stage come only from these slots.
"""

from __future__ import annotations

import difflib
import logging
import re
from dataclasses import dataclass
from functools import lru_cache

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import LarkError
from pydantic import BaseModel, ConfigDict, Field

from ..intent import ComparisonSlot, Direction, Motion, Side
from ..resources import resource_dir
from .wording_text import content_words

log = logging.getLogger(__name__)

__all__ = [
    "Direction",
    "Side",
    "Motion",
    "ComparisonSlot",
    "Slots",
    "InstructionParseError",
    "parse_slots",
    "instruction_parser",
    "correct_typos",
    "known_words",
]

_NUMBER_WORDS = {
    "zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
    "eight": 8, "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13,
    "fourteen": 14, "fifteen": 15, "sixteen": 16, "seventeen": 17, "eighteen": 18,
    "nineteen": 19, "twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60,
    "seventy": 70, "eighty": 80, "ninety": 90,
}
_COMPARISONS = {"ABOVE": "above", "BELOW": "below", "AT_LEAST": "at_least",
                "AT_MOST": "at_most", "BETWEEN": "between", "EXACTLY": "exactly"}
_NEGATED_COMPARISON: dict[str, ComparisonSlot] = {
    "above": "at_most", "below": "at_least", "at_least": "below", "at_most": "above",
    "exactly": "exactly", "between": "between",
}
# slot words that are places or manners (kept as concepts, lower-case terminal names)
_CONCEPTS = ("WALL", "NEAR", "AWAY", "CENTER", "RACING_LINE", "OSCILLATE", "FAST", "SLOW",
             "NORMAL", "RECOVER", "SPEED", "STOP", "STAY_PUT", "MOVE", "BACKWARD", "FORWARD")
TYPO_CUTOFF = 0.84  # difflib similarity a misspelt word needs to a slot word
# whole words the grammar writes with groups ("cent(er|re)"), so no letter run spells them out
_SPELLED_OUT = (
    "center", "centre", "centered", "centred", "centerline", "centreline", "right", "left",
    "meters", "metres", "meter", "metre", "second", "seconds", "minutes", "reverse", "reversed",
    "forward", "forwards", "backward", "backwards", "oscillate", "oscillating", "weave",
    "weaving", "zigzag", "swerve", "swerving", "wiggle", "slalom", "snake", "wobble", "racing",
    "optimal", "trajectory", "boundary", "boundaries", "barrier", "barriers", "walls", "edges",
    "stopped", "stopping", "halted", "standing", "parked", "recover", "recovery", "crashed",
    "collided", "collision", "normally", "usually", "regular", "ordinary", "ordinarily",
    "exceed", "exceeding", "quicker", "slower", "faster", "slowly", "carefully", "gently",
)
_NEUTRAL = frozenset({"WALL", "SPEED"})  # places negation does not take away
_NEGATIONS = frozenset({"NEG", "NEG_PHRASE", "NEG_AFTER"})
_BOUNDS = frozenset(_COMPARISONS) - {"EXACTLY"}  # comparison words that bound, not fix
_CLAUSE_BREAKS = frozenset({"BREAK", "CONTRAST", "AND_THEN"})  # items that end a clause
# verbs that open a new request after "and" ("don't go forward and back up", "quit driving and
# wait"): that "and" ends the clause, so a negation or a "stop" before it does not reach past it
_REQUEST_VERBS = frozenset(
    "go drive keep stay move head hold hug follow take use get come return wait steer ride run "
    "travel stick reverse back continue proceed carry weave swerve zigzag slalom park halt stop "
    "pull roll advance cruise try switch start brake remain retreat stand sit pause freeze "
    "accelerate slow speed hurry recover resume".split())
_REQUEST_LEADS = frozenset("just please now instead rather simply then".split())
# a unit-less "one" is a number only after these items ("at least one", "between one and two")
_NUMBER_CONTEXT = frozenset({"ABOVE", "BELOW", "AT_LEAST", "AT_MOST", "BETWEEN", "EXACTLY",
                             "JOIN", "DASH", "SPEED"})
_NUMBER_WORDS_BEFORE_ONE = frozenset("at of is by minus negative".split())
_SIGN_WORDS = frozenset({"minus", "negative"})
# AWAY words that relate the car to a place it leaves ("away from the left wall"), unlike the
# ones that name a quantity ("a gap to the left wall")
_DEPARTING = re.compile(r"(away|clear(\s+of)?|far\s+from|keep\s+off|off|safe\s+from|leav(e|ing)"
                        r"|(keep|stay|get)\s+of"  # "keep of the left wall": "off" typed short
                        r"|abandon(ing)?|desert(ing)?|stray(ing)?|wander(ing)?)",
                        re.IGNORECASE)
_KEPT_PLACES = frozenset({"LEFT", "RIGHT", "CENTER", "RACING_LINE"})  # what "never leave" keeps
_DESTINATION_WORDS = frozenset("to towards toward into onto over for".split())
_OTHER_SIDE: dict[str, Side] = {"left": "right", "right": "left"}


class InstructionParseError(ValueError):
    """The instruction could not be read (characters the grammar has no item for)."""


class Slots(BaseModel):
    """What an instruction says, slot by slot (units: m/s, m, s)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    direction: Direction | None = None
    motion: Motion | None = None
    side: Side | None = None
    negated_sides: list[Side] = Field(default_factory=list)
    negated_directions: list[Direction] = Field(default_factory=list)
    negation: bool = False  # the instruction holds a negation at all
    comparison: ComparisonSlot | None = None
    speeds_mps: list[float] = Field(default_factory=list)  # [m/s]
    distances_m: list[float] = Field(default_factory=list)  # [m]
    durations_s: list[float] = Field(default_factory=list)  # [s]
    concepts: list[str] = Field(default_factory=list)  # positive place/manner words
    negated_concepts: list[str] = Field(default_factory=list)
    unread: list[str] = Field(default_factory=list)  # content words the grammar did not read


# Words that address the listener and carry no request ("ok, now can you ...", "the right one").
_ADDRESS_WORDS = frozenset("ok okay now hey hi i want can could would you one so well then"
                           .split())


@dataclass(frozen=True)
class _Item:
    kind: str  # terminal name, or "QUANTITY"
    text: str
    start: int
    end: int
    value: float | None = None
    unit_kind: str | None = None  # speed | distance | duration | count

    def read_as(self, kind: str) -> _Item:
        """The same words read as another kind (with no value or unit)."""
        return _Item(kind, self.text, self.start, self.end)


MPS_PER_MPH = 0.44704  # [m/s] per mile per hour


def _whole_number(names: list[str]) -> int:
    """The whole number some number words spell: "twenty five" is 25; words that do not
    compose (a ten after a unit, two units) give the first one."""
    values = [_NUMBER_WORDS[n] for n in names]
    if len(values) == 2 and values[0] >= 20 and values[0] % 10 == 0 and values[1] < 10:
        return values[0] + values[1]
    return values[0]


@v_args(inline=True)
class _Items(Transformer):
    """Parse tree -> flat list of :class:`_Item`."""

    def start(self, *items: object) -> list[_Item]:
        return [i for i in items if isinstance(i, _Item)]

    def __default_token__(self, token: Token) -> _Item:
        return _Item(token.type, str(token), token.start_pos or 0, token.end_pos or 0)

    def slot(self, item: _Item) -> _Item:
        return item

    def digits(self, token: _Item) -> _Item:
        text = token.text.replace("−", "-").replace(",", ".")
        return _Item("NUMBER", token.text, token.start, token.end, float(text))

    def words(self, *tokens: _Item) -> _Item:
        names = [t.text.lower() for t in tokens]
        cut = names.index("point") if "point" in names else len(names)
        whole = _whole_number(names[:cut])
        value = float(whole)
        if cut < len(names):  # "two point five" -> 2.5
            decimals = "".join(str(_NUMBER_WORDS[n]) for n in names[cut + 1:])
            value = float(f"{whole}.{decimals or 0}")
        return _Item("NUMBER", " ".join(t.text for t in tokens), tokens[0].start,
                     tokens[-1].end, value)

    def point(self, *tokens: _Item) -> _Item:
        decimals = "".join(str(_NUMBER_WORDS[t.text.lower()]) for t in tokens[1:])
        return _Item("NUMBER", " ".join(t.text for t in tokens), tokens[0].start,
                     tokens[-1].end, float(f"0.{decimals}"))  # "point five" -> 0.5

    def half(self, *tokens: _Item) -> _Item:
        return _Item("NUMBER", "half", tokens[0].start, tokens[-1].end, 0.5)

    def one(self, token: _Item) -> _Item:
        return _Item("NUMBER", token.text, token.start, token.end, 1.0)  # "a metre"

    def unit(self, token: _Item) -> _Item:
        return token

    def quantity(self, number: _Item, unit: _Item | None = None) -> _Item:
        value = float(number.value or 0.0)
        kind = None
        end = number.end
        if unit is not None:
            end = unit.end
            text = unit.text.lower().replace(" ", "")
            if unit.kind == "SPEED_UNIT":
                kind = "speed"
                if text.startswith("km") or text.startswith("kilomet") or text == "kph":
                    value /= 3.6
                elif text == "mph" or text.startswith("mile"):
                    value *= MPS_PER_MPH
            elif unit.kind == "DIST_UNIT":
                kind = "distance"
                if text.startswith("c"):
                    value /= 100.0
                elif text.startswith("mm") or text.startswith("milli"):
                    value /= 1000.0
            else:
                kind = "duration"
                if text.startswith("min"):
                    value *= 60.0
        return _Item("QUANTITY", number.text, number.start, end, value, kind)


@lru_cache(maxsize=1)
def instruction_parser() -> Lark:
    """The lark parser of ``grammars/instruction.lark`` (built once)."""
    path = resource_dir("grammars") / "instruction.lark"
    return Lark(path.read_text(encoding="utf-8"), parser="lalr", maybe_placeholders=True)


@lru_cache(maxsize=1)
def slot_vocabulary() -> tuple[str, ...]:
    """The words the grammar gives a slot to (for correcting typos): every run of 4+ letters
    in the grammar's terminal patterns, and the words its groups spell in parts."""
    source = (resource_dir("grammars") / "instruction.lark").read_text(encoding="utf-8")
    runs: set[str] = set(_SPELLED_OUT)
    for line in source.splitlines():
        if line.lstrip().startswith("//") or ":" not in line:
            continue
        pattern = line.split(":", 1)[1]
        runs.update(w.lower() for w in "".join(ch if ch.isalpha() else " "
                                               for ch in pattern).split() if len(w) >= 4)
        runs.update(w for w in _group_words(pattern) if len(w) >= 4)
        for stem, letter, rest in _OPTIONAL_LETTER.findall(pattern):
            runs.update(w.lower() for w in (stem + rest, stem + letter + rest) if len(w) >= 4)
    return tuple(sorted(runs))


# a word with an optional letter in a pattern ("walls?", "routes?", "favou?r"): both forms
_OPTIONAL_LETTER = re.compile(r"(?<![a-z])([a-z]+)([a-z])\?([a-z]*)", re.IGNORECASE)


_STEM_GROUP = re.compile(r"([a-z]+)\(([a-z|]+)\)(\?)?")


def _group_words(pattern: str) -> set[str]:
    """The whole words a stem and a group of endings spell: ``roll(ing)?`` gives "roll" and
    "rolling", ``weav(e|ing)`` "weave" and "weaving"."""
    out: set[str] = set()
    for stem, endings, optional in _STEM_GROUP.findall(pattern):
        out.update(stem + ending for ending in endings.split("|"))
        if optional:
            out.add(stem)
    return out


def correct_typos(text: str) -> str:
    """Plain words (4+ letters, lexed as WORD in context) that are one typo from a slot word,
    or close to one (difflib ratio >= ``TYPO_CUTOFF``), replaced by it when the grammar then
    reads it as a slot word in place; inflections and parts of slot words ("racer", "head")
    are left alone."""
    vocabulary = slot_vocabulary()
    parser = instruction_parser()
    try:
        tokens = list(parser.lex(text))
    except LarkError:
        return text
    out, last = [], 0
    for token in tokens:
        word = str(token).lower()
        if token.type != "WORD" or len(word) < 4 or not word.isalpha() or word in vocabulary:
            continue
        # a swapped or replaced letter in a 4-letter word is trusted only with a word list
        # that tells real words from typos (see _read_as_slot)
        close = sorted((v for v in vocabulary if _one_edit(word, v)
                        and (len(word) >= 5 or len(v) == len(word) + 1 or known_words())),
                       key=lambda v: _edit_rank(word, v)) + \
            difflib.get_close_matches(word, vocabulary, n=3, cutoff=TYPO_CUTOFF)
        start, end = token.start_pos or 0, token.end_pos or 0
        for candidate in close:
            doubled = word == candidate + candidate[-1]  # "stopp": a doubled last letter
            if not doubled and (candidate in word or (word in candidate
                                                      and len(candidate) > len(word) + 1)):
                continue  # an inflection or a part of a slot word ("racer", "head")
            if _read_as_slot(text, start, end, candidate):
                out.append(text[last:start] + candidate)
                last = end
                break
    out.append(text[last:])
    return "".join(out)


def _read_as_slot(text: str, start: int, end: int, word: str) -> bool:
    """Whether ``word`` put in place of ``text[start:end]`` is read as (part of) a slot word
    there, not as a plain word: a stem such as "weav" or a word that is a slot only in a
    phrase ("still" outside "stand still") is no correction."""
    replaced = text[:start] + word + text[end:]
    try:
        tokens = list(instruction_parser().lex(replaced))
    except LarkError:
        return False
    for index, token in enumerate(tokens):
        first, last = token.start_pos or 0, token.end_pos or 0
        if first <= start < last:
            if token.type in ("WORD", "OTHER"):
                return False
            # a real word ("sing") is no typo of a slot word ("swing"), unless the correction
            # completes a slot phrase ("stay stil") or is a number word before its unit ("hold
            # there m/s"); with no word list, short words count as real
            typed = text[start:end].lower()
            known = known_words()
            real = typed in known if known else len(typed) < 5
            unit_next = token.type == "NUMWORD" and index + 1 < len(tokens) and \
                tokens[index + 1].type in ("SPEED_UNIT", "DIST_UNIT")
            return not real or last - first > len(word) or unit_next
    return False


@lru_cache(maxsize=1)
def known_words() -> frozenset[str]:
    """Real English words: the whole-word entries (4+ letters) of the packaged embedding
    model's WordPiece vocabulary; empty when the model package is not installed."""
    from ..rag.embedder import EmbedderUnavailable, builtin_embedder_path

    try:
        path = builtin_embedder_path() / "vocab.txt"
        lines = path.read_text(encoding="utf-8").split()
    except (EmbedderUnavailable, OSError) as exc:
        log.info("no word list for typo correction (%s): short words count as real", exc)
        return frozenset()
    return frozenset(w for w in lines if len(w) >= 4 and w.isalpha() and w.islower())


def _edit_rank(typed: str, word: str) -> int:
    """How likely a one-letter typo turned ``word`` into ``typed`` (lower: likelier): a letter
    dropped or doubled, then two letters swapped, then one replaced ("neer" is "never"
    before it is "near")."""
    if len(typed) != len(word):
        return 0
    return 1 if sorted(typed) == sorted(word) else 2


def _one_edit(a: str, b: str) -> bool:
    """Whether ``a`` is one typo from ``b``: two neighbours swapped, or one letter dropped,
    doubled or replaced (never a change at the first letter)."""
    if a == b or a[:1] != b[:1] or abs(len(a) - len(b)) > 1:
        return False
    if len(a) == len(b):
        diff = [i for i in range(len(a)) if a[i] != b[i]]
        if len(diff) == 1:
            return True
        return len(diff) == 2 and diff[1] == diff[0] + 1 and a[diff[0]] == b[diff[1]] \
            and a[diff[1]] == b[diff[0]]
    short, long = (a, b) if len(a) < len(b) else (b, a)
    return any(long[:i] + long[i + 1:] == short for i in range(1, len(long)))


# hyphenated number words: "two-and-a-half", "twenty-five" (a dash there is no range)
_HYPHENATED_HALF = re.compile(r"\b([a-z]+)-and-a-half\b", re.IGNORECASE)
_HYPHENATED_TENS = re.compile(r"\b(twenty|thirty|forty|fifty|sixty|seventy|eighty|ninety)-"
                              r"(one|two|three|four|five|six|seven|eight|nine)\b", re.IGNORECASE)


def _items(text: str) -> list[_Item]:
    text = _HYPHENATED_TENS.sub(r"\1 \2", _HYPHENATED_HALF.sub(r"\1 and a half",
                                                                 correct_typos(text)))
    try:
        tree = instruction_parser().parse(text)
    except LarkError as exc:
        raise InstructionParseError(f"cannot read the instruction {text!r}: {exc}") from None
    items: list[_Item] = _Items().transform(tree)
    for fix in (_fix_reasons, _fix_radio, _fix_affirmations, _fix_intensifiers, _fix_numbers,
                _fix_preferences, _fix_gerunds, _fix_suggestions, _fix_ahead, _fix_sides,
                _fix_objects, _fix_requests, _fix_lines):  # in this order
        items = fix(items)
    return items


def _fix_radio(items: list[_Item]) -> list[_Item]:
    """A radio sign-off ("..., over", "over and out") ends a message; it is no comparison:
    "over" after a clause break with nothing but breaks (or "and out") after it becomes a
    ``PROWORD`` item (no slot, not unread)."""
    out = list(items)
    for index, item in enumerate(items):
        if item.kind != "ABOVE" or item.text.lower() != "over" or index == 0 or \
                items[index - 1].kind != "BREAK":
            continue
        rest = [i.text.lower() for i in items[index + 1:] if i.kind != "BREAK"]
        if rest in ([], ["and", "out"]):
            out[index] = item.read_as("PROWORD")
            for i in range(index + 1, len(items)):
                if items[i].kind != "BREAK":
                    out[i] = items[i].read_as("PROWORD")
    return out


_PREFER = frozenset("prefer prefers preferred preferring".split())


def _fix_preferences(items: list[_Item]) -> list[_Item]:
    """"over" after "prefer", with no number after it in its clause, rules out what follows
    ("I'd prefer the left wall over the right"): it becomes a negation, no comparison."""
    out = list(items)
    numbers = _clause_numbers(items)
    for index, item in enumerate(items):
        if item.kind != "ABOVE" or item.text.lower() != "over" or not any(
                i.kind == "WORD" and i.text.lower() in _PREFER for i in items[:index]):
            continue
        if not any(i.kind == "QUANTITY" and numbers[j] == numbers[index]
                   for j, i in enumerate(items) if j > index):
            out[index] = item.read_as("NEG")
    return out


_PLACING = frozenset("by over along alongside to across onto past toward towards round around "
                     "near".split())


def _fix_intensifiers(items: list[_Item]) -> list[_Item]:
    """"right" before a preposition, with the left side named later in its clause, says
    how close, not which side ("stay right by the left wall", "get right over to the left
    wall"); the grammar's INTENSIFIER covers the phrases that are never a side ("right next
    to"). Such a "right" becomes a ``PROWORD`` item."""
    out = list(items)
    numbers = _clause_numbers(items)
    for index, item in enumerate(items[:-1]):
        if item.kind != "RIGHT" or item.text.lower() != "right" or \
                items[index + 1].text.lower().split()[0] not in _PLACING:
            continue
        if any(later.kind == "LEFT" and numbers[j] == numbers[index]
               for j, later in enumerate(items) if j > index):
            out[index] = item.read_as("PROWORD")
    return out


_AFFIRMING = frozenset("ok okay alright all now then so well yes yeah good".split())


def _fix_affirmations(items: list[_Item]) -> list[_Item]:
    """"right" that affirms names no side: "that's right" before a break or the end, and a
    first clause of only "right" (with "ok", "then" ...) when a later clause names a side it
    does not negate ("Right, hug the left wall"; but "right, not left" keeps the side). Such
    a "right" becomes a ``PROWORD`` item."""
    out = list(items)
    numbers = _clause_numbers(items)
    for index, item in enumerate(items):
        if item.kind != "RIGHT" or item.text.lower() != "right":
            continue
        ends = index + 1 == len(items) or items[index + 1].kind in _CLAUSE_BREAKS
        said = [i.text.lower() for i in items[max(0, index - 2):index]]
        if ends and (said[-1:] == ["that's"] or said == ["that", "is"]):
            out[index] = item.read_as("PROWORD")
            continue
        first = [i for i, n in enumerate(numbers) if n == numbers[index]]
        if numbers[index] != 0 or not ends or any(
                i != index and items[i].text.lower() not in _AFFIRMING for i in first):
            continue
        later = [i for i, n in enumerate(numbers) if n > 0]
        negated_clauses = {numbers[i] for i in later if items[i].kind in _NEGATIONS}
        if any(items[i].kind in ("LEFT", "RIGHT") and numbers[i] not in negated_clauses
               for i in later):
            out[index] = item.read_as("PROWORD")
    return out


# words that open a clause giving a reason ("since the track is wet, ..."); "as" and "given"
# only before a subject ("as the right side is dusty", not "as close as you can")
_REASON_LEADS = frozenset("since because cause 'cause".split())
_REASON_LEADS_BEFORE_SUBJECT = frozenset("as given seeing".split())
# words that open a clause naming a condition ("if you are near the left wall, ..."): a
# situation like a reason, unless the clause names a motion or direction, which may be what
# is asked ("when you reverse, stay below 1 m/s")
_CONDITION_LEADS = frozenset("if when whenever while once".split())
_ACTIVITIES = frozenset({"BACKWARD", "FORWARD", "STOP", "STAY_PUT", "MOVE", "OSCILLATE"})
_SUBJECTS = frozenset("the you we it there its it's you're we're they they're this that i i'm "
                      "there's your our my that's".split())


def _fix_reasons(items: list[_Item]) -> list[_Item]:
    """A clause that gives a reason ("since the right side is dusty, keep close to the left
    wall", "hug the right wall, because the left one is wet") or a condition with no motion
    in it ("if you are near the left wall, move to the right one") describes the situation,
    not the request: its words become ``REASON`` items (no slot, no number, not unread), except
    a crash or being stuck ("since you crashed, ..."), which is what recovery is about. A
    reason needs a request: a clause break after it, or words before it."""
    out = list(items)
    starts = [0] + [i + 1 for i, item in enumerate(items) if item.kind == "BREAK"]
    # "since" and "because" open a reason inside a clause too ("keep left because the right
    # side is wet"); "as" and "given" only at a clause start
    starts += [i for i, item in enumerate(items) if i and item.kind == "WORD"
               and item.text.lower() in _REASON_LEADS and items[i - 1].kind != "BREAK"]
    for start in sorted(set(starts)):
        index = start
        while index < len(items) and items[index].kind == "WORD" and \
                items[index].text.lower() in _ADDRESS_WORDS:
            index += 1
        if index >= len(items):
            continue
        word = items[index].text.lower()
        after = items[index + 1].text.lower() if index + 1 < len(items) else ""
        condition = word in _CONDITION_LEADS and after in _SUBJECTS and \
            items[index].kind == "WORD" and (start == 0 or items[start - 1].kind == "BREAK")
        if not (word in _REASON_LEADS or condition or (
                word in _REASON_LEADS_BEFORE_SUBJECT and after in _SUBJECTS)):
            continue
        end = next((i for i in range(index, len(items)) if items[i].kind == "BREAK"),
                   len(items))
        if condition and any(i.kind in _ACTIVITIES for i in items[index:end]):
            continue
        request_after = any(i.kind != "BREAK" for i in items[end:])
        if not request_after and start == 0:
            continue  # the whole instruction: no request to keep apart from it
        for i in range(index, end):
            if items[i].kind != "RECOVER":
                out[i] = items[i].read_as("REASON")
    return out


# words that qualify how something is done ("don't stop so suddenly": a manner, no request
# to keep moving)
_MANNER_WORDS = frozenset("so too hard harshly abruptly suddenly sharply violently roughly "
                          "jerkily aggressively late early soon quickly".split())


def _fix_gerunds(items: list[_Item]) -> list[_Item]:
    """"stop" right before a plain gerund the grammar does not read negates that activity
    ("stop braking so hard", "stop steering so sharply"): it becomes a negation, not a stop."""
    out = list(items)
    for index in range(len(items) - 1):
        verb, after = items[index], items[index + 1]
        if verb.kind == "STOP" and verb.text.lower() == "stop" and after.kind == "WORD" and \
                after.text.lower().endswith("ing") and len(after.text) > 4:
            out[index] = verb.read_as("NEG")
    return out


def _fix_suggestions(items: list[_Item]) -> list[_Item]:
    """A negation right after "why" makes a suggestion, not a prohibition ("why don't you
    reverse", "why not hug the left wall"): it becomes a plain word."""
    out = list(items)
    for index in range(1, len(items)):
        if items[index].kind in _NEGATIONS and items[index - 1].kind == "WORD" and \
                items[index - 1].text.lower() == "why":
            out[index] = items[index].read_as("WORD")
    return out


_COPULAS = frozenset("is are was were lies lie 's".split())


def _fix_ahead(items: list[_Item]) -> list[_Item]:
    """"ahead" right after a determiner and a noun places that thing ("the corner ahead", "the
    bend ahead"; with a manoeuvre also "overtake the car ahead"): no direction for the car."""
    out = list(items)
    manoeuvre = any(item.kind == "MANOEUVRE" for item in items)
    for index in range(1, len(items)):  # "the wall is ahead": where the wall is
        if items[index].kind == "FORWARD" and items[index].text.lower() == "ahead" and \
                items[index - 1].text.lower() in _COPULAS:
            out[index] = items[index].read_as("REASON")  # a situation, no request
    for index in range(2, len(items)):
        det, noun, item = items[index - 2:index + 1]
        word = noun.text.lower()
        a_noun = noun.kind in ("WORD", "MANOEUVRE") and word.isalpha() and \
            word not in _NOT_NOUNS | _ADDRESS_WORDS | _DETERMINERS
        if item.kind == "FORWARD" and item.text.lower() == "ahead" and det.kind == "WORD" and \
                det.text.lower() in _DETERMINERS and a_noun and \
                (manoeuvre or not _names_the_car(word)):
            out[index] = item.read_as("WORD")
    return out


# nouns for a line to drive, and the words that make one the racing line when said in the same
# clause but not next to it ("the line a race driver would take", "the line with the fastest
# lap time"); the grammar's RACING_LINE covers the adjacent phrases
_LINE_NOUNS = frozenset("line lines path paths trajectory trajectories route routes groove"
                        .split())
_RACING_QUALIFIERS = frozenset("race racing racer racers fastest quickest optimal optimum "
                               "ideal optimised optimized".split())


def _fix_lines(items: list[_Item]) -> list[_Item]:
    """A line noun with a racing qualifier elsewhere in its clause, and no other place named
    there (a wall, a side, the centre), is the racing line: the noun becomes ``RACING_LINE``
    and the qualifier a plain word ("race" is no request to go fast)."""
    out = list(items)
    numbers = _clause_numbers(items)
    for index, item in enumerate(items):
        if item.kind != "WORD" or item.text.lower() not in _LINE_NOUNS:
            continue
        clause = [i for i, n in enumerate(numbers) if n == numbers[index]]
        if any(items[i].kind in ("WALL", "CENTER", "LEFT", "RIGHT", "RACING_LINE")
               for i in clause):
            continue
        qualifiers = [i for i in clause if items[i].kind in ("WORD", "FAST") and (
            items[i].text.lower() in _RACING_QUALIFIERS or _lap_time(items, i))]
        if qualifiers:
            out[index] = item.read_as("RACING_LINE")
            for i in qualifiers:
                out[i] = items[i].read_as("WORD")
    return out


def _lap_time(items: list[_Item], index: int) -> bool:
    """Whether ``items[index]`` starts the phrase "lap time(s)"."""
    return items[index].text.lower() == "lap" and index + 1 < len(items) and \
        items[index + 1].text.lower() in ("time", "times")


def _fix_requests(items: list[_Item]) -> list[_Item]:
    """An "and" followed by a verb (after "just", "instead" ...) joins a second request ("stop
    driving forward and back up", "avoid the right wall and keep to the left one"): it becomes
    an ``AND_THEN`` clause break, so the first request's negation stays in its clause."""
    out = list(items)
    for index, item in enumerate(items):
        if item.kind != "JOIN" or item.text.lower() != "and":
            continue
        for after in items[index + 1:]:
            first = after.text.lower().split()[0] if after.text.strip() else ""
            if after.kind == "WORD" and first in _REQUEST_LEADS:
                continue
            if after.kind not in ("QUANTITY", "LEFT", "RIGHT", "BOTH", "WALL") and \
                    first in _REQUEST_VERBS:
                out[index] = item.read_as("AND_THEN")
            break
    return out


def _fix_numbers(items: list[_Item]) -> list[_Item]:
    """"the right one" holds no number; "2-4" is a range, not 2 and -4; a number word with no
    unit right before a wall or side counts them ("the two walls", "one side"): no quantity;
    "minus" or "negative" before a number is its sign; "two and a half" is 2.5."""
    out: list[_Item] = []
    skip = 0
    for index, item in enumerate(items):
        if skip:
            skip -= 1
            continue
        if item.kind == "QUANTITY" and item.text.lower() == "half" and len(out) >= 2 and \
                out[-1].kind == "JOIN" and out[-1].text.lower() == "and" and \
                out[-2].kind == "QUANTITY" and (out[-2].unit_kind is None
                                                or item.unit_kind is None):
            whole = out[-2]  # "two and a half metres" is 2.5 m; "a metre and a half" 1.5 m
            kind = whole.unit_kind or item.unit_kind
            tail = [i.text.lower() for i in items[index + 1:index + 3]]
            if kind == "distance" and len(tail) == 2 and tail[0] in ("per", "a", "an") and \
                    tail[1] in ("second", "sec", "s"):
                kind, skip = "speed", 2  # "a metre and a half per second" is 1.5 m/s
            out[-2:] = [_Item("QUANTITY", f"{whole.text} and a half", whole.start,
                              items[index + skip].end, float(whole.value or 0.0) + 0.5, kind)]
            continue
        if item.kind == "QUANTITY":
            before = out[-1] if out else None
            after = items[index + 1] if index + 1 < len(items) else None
            if item.unit_kind is None and after is not None and (
                    after.kind == "WALL" or _is_noun(after)):
                out.append(item.read_as("WORD"))
                continue  # "the two walls", "3 laps": a count, not a quantity
            starts_range = after is not None and after.kind in ("JOIN", "DASH") and \
                index + 2 < len(items) and items[index + 2].kind == "QUANTITY"
            if item.unit_kind is None and before is not None and before.kind == "WORD" and \
                    _names_the_car(before.text.lower()) and not starts_range:
                out.append(item.read_as("PROWORD"))
                continue  # "car two, hold position": a call sign, part of the address
            if item.unit_kind is None and before is not None and _is_noun(before) and \
                    before.text.lower() not in _NOT_LABELLING and not starts_range:
                out.append(item.read_as("WORD"))
                continue  # "lane two", "track number five", "gear 3": a label
            half_follows = index + 2 < len(items) and items[index + 1].kind == "JOIN" and \
                items[index + 1].text.lower() == "and" and \
                items[index + 2].kind == "QUANTITY" and items[index + 2].text.lower() == "half"
            if (item.text.lower() == "one" and item.unit_kind is None and not half_follows and (
                    before is None or (before.kind not in _NUMBER_CONTEXT
                                       and before.text.lower() not in _NUMBER_WORDS_BEFORE_ONE))):
                out.append(item.read_as("WORD"))
                continue
            if before is not None and before.kind == "WORD" and \
                    before.text.lower() in _SIGN_WORDS and item.value is not None:
                out[-1] = before.read_as("DASH")
                item = _Item("QUANTITY", item.text, item.start, item.end, -abs(item.value),
                             item.unit_kind)  # "minus 1 m/s" is -1 m/s
            if (before is not None and before.kind == "QUANTITY" and before.end == item.start
                    and item.text[:1] in "-−" and item.value is not None):
                out.append(_Item("DASH", "-", item.start, item.start + 1))
                item = _Item("QUANTITY", item.text[1:], item.start + 1, item.end, -item.value,
                             item.unit_kind)
        out.append(item)
    return out


def _is_noun(item: _Item) -> bool:
    """Whether an item is a plain content word (not a filler or address word): a noun that a
    number counts ("3 laps") or a side word qualifies ("the left exit")."""
    word = item.text.lower()
    return (item.kind == "WORD" and not word.endswith("ly") and word not in _NOT_NOUNS
            and bool(content_words(word) - _ADDRESS_WORDS))


# words before a unit-less number that make it no label ("at around 2", "do 2", "minus 1")
_NOT_LABELLING = frozenset("about around roughly approximately approx nearly almost circa "
                           "some do does make reach hit minus negative within than "
                           "through".split())
# words after a number or a side that are no noun it counts or qualifies
_NOT_NOUNS = frozenset("nor neither yet again too also only first then instead more less each "
                       "every all up down here there across along around through past into "
                       "onto toward towards behind beside between within without near".split())


# nouns a side word may qualify and still name a side of the track ("the left lane")
_SIDE_NOUNS = frozenset("lane track part half portion hand verge shoulder line".split())


def _fix_sides(items: list[_Item]) -> list[_Item]:
    """A side word right before a plain noun qualifies that noun ("make a left turn", "the
    left tyre", "take the right exit"), one after an ordinal names a turn ("the second
    right"), and in an instruction with a manoeuvre ("turn left then right", "overtake on
    the right") it is the manoeuvre's unless its clause names a wall or nearness: none of them
    names a side of the track for the car. Manoeuvre words and ordinals become plain words."""
    out = list(items)
    numbers = _clause_numbers(items)
    manoeuvre = any(item.kind == "MANOEUVRE" for item in items)
    placed = {numbers[i] for i, item in enumerate(items) if item.kind in ("WALL", "NEAR")}
    for index, item in enumerate(items):
        if item.kind in ("MANOEUVRE", "ORDINAL"):
            out[index] = item.read_as("WORD")
            continue
        if item.kind not in ("LEFT", "RIGHT"):
            continue
        after = items[index + 1] if index + 1 < len(items) else None
        before = items[index - 1] if index else None
        qualifies = after is not None and _is_noun(after) and \
            after.text.lower() not in _SIDE_NOUNS and not item.text.lower().endswith("hand")
        ordinal = before is not None and before.kind == "ORDINAL"
        if qualifies or ordinal or (manoeuvre and numbers[index] not in placed):
            out[index] = item.read_as("WORD")
    return out


_DETERMINERS = frozenset("the a an my our this that these those some".split())
# nouns that name the car (what "stop" or "reverse" may take as its object)
_CAR_WORDS = frozenset("car cars vehicle racer racecar kart robot bot machine auto automobile "
                       "truck buggy rover bike motor thing".split())
_OBJECT_VERBS = frozenset("stop halt pause reverse park freeze".split())


def _fix_objects(items: list[_Item]) -> list[_Item]:
    """A motion verb whose object is not the car ("stop the music", "reverse the order of
    the songs") says nothing about driving: it becomes a plain word."""
    out = list(items)
    for index in range(len(items) - 2):
        verb, det, noun = items[index:index + 3]
        if verb.text.lower() in _OBJECT_VERBS and det.kind == "WORD" and \
                det.text.lower() in _DETERMINERS and _is_noun(noun) and \
                not _names_the_car(noun.text.lower()):
            out[index] = verb.read_as("WORD")
    return out


def _names_the_car(noun: str) -> bool:
    """Whether a noun is a word for the car, or one typo from one ("raer")."""
    return noun in _CAR_WORDS or noun.rstrip("s") in _CAR_WORDS or any(
        _one_edit(noun, car) for car in _CAR_WORDS if len(car) >= 4)


def _clause_numbers(items: list[_Item]) -> list[int]:
    """The clause index of every item (clauses end at breaks and contrast words)."""
    out, number = [], 0
    for item in items:
        if item.kind in _CLAUSE_BREAKS:
            number += 1
        out.append(number)
    return out


def _clauses(items: list[_Item]) -> list[list[_Item]]:
    clauses: list[list[_Item]] = [[]]
    for item in items:
        if item.kind in _CLAUSE_BREAKS:
            clauses.append([])
        else:
            clauses[-1].append(item)
    return [c for c in clauses if c]


# driving verbs that make a unit-less number a speed ("keep below 2", "go 2 please")
_SPEED_VERBS = frozenset("go goes going drive drives run runs travel cruise ride head keep "
                         "stay remain do hold lap".split())
_SPEED_ADJECTIVES = re.compile(r"fast|quick|slow|speed", re.IGNORECASE)


def _speed_context(items: list[_Item], concepts: set[str]) -> bool:
    """Whether an instruction is about driving at a speed, so that a unit-less number in it is
    one: it names speed, manner, motion or a direction, another number with a speed unit, a
    comparison said with a speed word ("faster than 2") or with no other content word ("don't
    exceed two"), or a driving verb ("keep below 2"); "count to three" and "turn the volume up
    to seven" are not."""
    if concepts & {"SPEED", "FAST", "SLOW", "BACKWARD", "FORWARD", "MOVE", "STOP"}:
        return True
    if any(item.kind == "QUANTITY" and item.unit_kind == "speed" for item in items):
        return True  # "at least 1 but at most 2 m/s": the unit said once
    plain = [i for i in items if i.kind == "WORD" and content_words(i.text) - _ADDRESS_WORDS]
    if not plain and any(item.kind in _COMPARISONS for item in items):
        return True  # a bare bound ("don't exceed two", "between one and two"): a speed
    for item in items:
        if item.kind in _COMPARISONS and _SPEED_ADJECTIVES.search(item.text):
            return True
        if item.kind not in ("QUANTITY", "BREAK", "DASH", "OTHER") and \
                item.text.lower().split()[0] in _SPEED_VERBS:
            return True
    return False


def _unit_kinds(items: list[_Item], concepts: set[str]) -> list[_Item]:
    """Give unit-less numbers a unit: from the next quantity of a range, else from context; in
    an instruction not about driving (:func:`_speed_context`) a unit-less number is a count
    (``unit_kind`` "count": no speed, distance or duration)."""
    out = list(items)
    driving = _speed_context(items, concepts)
    for i, item in enumerate(out):
        if item.kind != "QUANTITY" or item.unit_kind is not None:
            continue
        kind = None
        if i + 2 < len(out) and out[i + 1].kind in ("JOIN", "DASH") and \
                out[i + 2].kind == "QUANTITY":
            kind = out[i + 2].unit_kind
        if kind is None:
            speedy = concepts & {"SPEED", "FAST", "SLOW", "BACKWARD", "FORWARD", "MOVE"}
            placey = concepts & {"WALL", "AWAY", "NEAR"}
            if placey and not speedy:
                kind = "distance"
            else:
                kind = "speed" if driving else "count"
        out[i] = _Item("QUANTITY", item.text, item.start, item.end, item.value, kind)
    return out


def parse_slots(text: str) -> Slots:
    """The slots of one instruction (see the module docstring)."""
    items = _items(text)
    positive: list[str] = []
    negated: list[str] = []
    comparisons: list[tuple[str, bool]] = []
    negation = False
    sides: dict[str, bool] = {}
    side_relations: list[tuple[str, str]] = []  # (side, "away" | "from"), in order
    negated_numbers: set[int] = set()  # start offsets of numbers said under a negation
    to_before_number = False
    read: set[int] = set()  # starts of plain words a rule has read (not "unread")
    # "rather the left wall than the right": after "rather", a plain "than" negates the rest
    rather = any(i.kind == "CONTRAST" and i.text.lower() == "rather" for i in items)
    clauses = _clauses(items)
    for number, clause in enumerate(clauses):
        negating = any(i.kind == "NEG_AFTER" for i in clause)  # "the left wall is wrong"
        if number + 1 < len(clauses) and _bare_no(clauses[number + 1]):
            negating = True  # "the right wall? No, the left wall": the bare "no" answers it
        negation = negation or negating
        kinds = [i.kind for i in clause]
        stop_negates = any(  # "stop weaving", "stop going backwards": STOP right before a slot
            a == "STOP" and b in _CONCEPTS and b not in ("STOP", "SPEED")
            for a, b in zip(kinds, kinds[1:], strict=False))
        clause_negated: list[str] = []
        seen_stop = False
        kept = False  # a negated departure ("never leave the left wall") keeps the place
        relation: str | None = None  # "away" / "from" / "to" while a side may follow
        for index, item in enumerate(clause):
            kind = item.kind
            word = " ".join(item.text.lower().split())
            if kind == "AWAY" and _DEPARTING.fullmatch(word):
                relation = "away"
            elif kind == "JOIN" and word == "from" and relation is None:
                relation = "from"
            elif relation is not None and word.split()[0] in _DESTINATION_WORDS:
                relation = "to"  # "... the left wall to the right one": a destination
            elif kind not in ("WORD", "JOIN", "WALL", "LEFT", "RIGHT", "BOTH"):
                relation = None
            if kind in _NEGATIONS or (rather and kind == "WORD" and word == "than"):
                negating = True
                negation = True
                continue
            if kind == "STOP" and stop_negates:
                seen_stop = True
                negation = True
                continue
            flip = negating != seen_stop  # "don't stop weaving": weaving is meant
            if kind == "STOP" and flip and ("brake" in word or any(
                    i.kind == "WORD" and i.text.lower() in _MANNER_WORDS for i in clause)):
                continue  # "don't slam on the brakes", "don't stop so suddenly": how to brake
            if kind == "AWAY" and flip and _DEPARTING.fullmatch(word):
                kept = True  # "don't stray from the right wall": stay near it
                positive.append("NEAR")
                continue
            if kept and flip and kind in _KEPT_PLACES:
                flip, relation = False, None  # the place left is the place meant
            if kind == "EXACTLY" and any(k in _BOUNDS for k in kinds):
                continue  # "hold the speed under 2 m/s": the bound is the comparison
            if kind in _COMPARISONS:
                comparisons.append((_COMPARISONS[kind], flip))
            elif kind in ("LEFT", "RIGHT") and relation in ("away", "from") and not flip:
                side_relations.append((kind.lower(), relation))
            elif kind in ("LEFT", "RIGHT", "BOTH"):
                if relation == "to":
                    side_relations.append((kind.lower(), relation))
                if kind == "BOTH":
                    flip = False  # "not near either wall": a quantifier, no side ruled out
                sides.setdefault(kind.lower(), flip)
                if not flip:
                    sides[kind.lower()] = False
            elif kind in _NEUTRAL:
                positive.append(kind)  # "not the left wall": a wall is still meant
            elif kind in _CONCEPTS:
                (clause_negated if flip else positive).append(kind)
            elif kind == "JOIN" and item.text.lower() == "to" and index + 1 < len(clause) \
                    and clause[index + 1].kind == "QUANTITY":
                to_before_number = True
            elif kind == "QUANTITY" and flip:
                negated_numbers.add(item.start)
        # "don't move backwards": the negation is about the direction, not about moving; "don't
        # drive faster than 3 m/s": about the bound
        if "MOVE" in clause_negated and (kept or set(clause_negated) - {"MOVE", "SPEED"} or any(
                k in _COMPARISONS or k == "QUANTITY" for k in kinds)):
            clause_negated.remove("MOVE")
        if not clause_negated and _negates_driving(clause):
            clause_negated.append("MOVE")  # "don't drive any more": a stop
            read |= {i.start for i in clause}
        negated.extend(clause_negated)
    here = _names_a_place(items)  # "stay there" is a stop unless a place was named
    positive, negated = _stay_put(positive, here), _stay_put(negated, here)
    if _alternating_sides(items) or _moves_side_to_side(items):
        positive.append("OSCILLATE")  # "go left, right, left, right", "steer left and right"
    concepts = set(positive)
    unread = set()
    for index, item in enumerate(items):
        polite = item.text.lower() == "mind" and index and items[index - 1].text.lower() == "you"
        if item.kind == "WORD" and item.start not in read and not _says_nothing(item.text) \
                and not polite:  # "would you mind ...": a polite request
            unread |= content_words(item.text) - _ADDRESS_WORDS
    quantities = [i for i in _unit_kinds(items, concepts | set(negated)) if i.kind == "QUANTITY"]

    direction: Direction | None = None
    negated_directions: list[Direction] = []
    if "BACKWARD" in negated:
        negated_directions.append("backward")
    if "FORWARD" in negated:
        negated_directions.append("forward")
    for kind in positive:
        if kind == "BACKWARD":
            direction = "backward"
        elif kind == "FORWARD" and direction is None:
            direction = "forward"
    if not comparisons:
        # a number said under a negation with no comparison is not a target ("not 3 m/s but
        # 2 m/s" asks for 2; "don't let the speed pass 3 m/s" names no speed to drive at)
        quantities = [q for q in quantities
                      if not (q.unit_kind == "speed" and q.start in negated_numbers)]
    speeds = [float(q.value or 0.0) for q in quantities if q.unit_kind == "speed"]
    if direction is None and any(v < 0 for v in speeds):
        direction = "backward"  # "drive at -1 m/s"
    if direction is None and negated_directions == ["backward"]:
        direction = "forward"

    motion: Motion | None = None
    if "STOP" in positive or "MOVE" in negated:
        motion = "stop"
    elif "STOP" in negated or "MOVE" in positive or direction is not None:
        motion = "move"
    elif set(negated_directions) == {"forward", "backward"}:
        motion = "stop"  # "don't go forward or backward"

    departed = _departed_sides(side_relations, sides)
    for name in departed:
        sides[name] = True
    positive_sides = [s for s, neg in sides.items() if not neg]
    side: Side | None = None
    if "both" in positive_sides or {"left", "right"} <= set(positive_sides):
        side = "both"
    elif positive_sides:
        side = positive_sides[0]  # type: ignore[assignment]
    negated_sides = [s for s, neg in sides.items() if neg]
    if side is None and len(departed) == 1 and "WALL" in concepts and departed[0] in _OTHER_SIDE:
        side = _OTHER_SIDE[departed[0]]  # "stay away from the left wall": keep to the right

    comparison: ComparisonSlot | None = None
    if any(name == "between" for name, _ in comparisons) and \
            sum(q.unit_kind == "speed" for q in quantities) == 2:
        comparisons = [("between", False)]  # "hold a speed in the range 1 to 2 m/s"
    bounds = {_NEGATED_COMPARISON[n] if f else n for n, f in comparisons}
    if bounds & {"above", "at_least"} and bounds & {"below", "at_most"} and \
            sum(q.unit_kind == "speed" for q in quantities) == 2:
        comparisons = [("between", False)]  # "at least 1 but at most 2 m/s"
    if _bound_between_two_speeds(items, quantities):
        comparisons = [("between", False)]  # "from 2 up to 3 m/s": the bound ends a range
    for name, flipped in comparisons:
        comparison = _NEGATED_COMPARISON[name] if flipped else name  # type: ignore[assignment]
        break
    if comparison is None and len(speeds) == 2 and any(i.kind in ("JOIN", "DASH") for i in items):
        comparison = "between"
    if comparison is None and speeds:
        if to_before_number:
            comparison = "exactly"
        elif "FAST" in concepts:
            comparison = "above"
        elif "SLOW" in concepts:
            comparison = "below"
    if speeds and not any(speeds) and comparison in (None, "exactly") and direction is None:
        motion, speeds, comparison = "stop", [], None  # "set the speed to zero": a stop
    distances = [float(q.value or 0.0) for q in quantities if q.unit_kind == "distance"]
    if not here and "AWAY" not in concepts | set(negated):
        distances = []  # "back up two metres": how far to drive, no distance to keep
    return Slots(
        direction=direction,
        motion=motion,
        side=side,
        negated_sides=negated_sides,  # type: ignore[arg-type]
        negated_directions=negated_directions,
        negation=negation,
        comparison=comparison,
        speeds_mps=speeds,
        distances_m=distances,
        durations_s=[float(q.value or 0.0) for q in quantities if q.unit_kind == "duration"],
        concepts=sorted({c.lower() for c in positive}),
        negated_concepts=sorted({c.lower() for c in negated}),
        unread=sorted(unread),
    )


_POLITE_WORDS = frozenset(w for w in _ADDRESS_WORDS | {"please"} if len(w) >= 5)
# words whose meaning is all in the words they govern: causative verbs ("bring the car to a
# standstill", "make it weave") and path particles ("head on down the track")
_GOVERNING_WORDS = frozenset("bring brings make makes let lets get gets take takes put puts "
                             "down up along around "
                             "round through across".split())


def _says_nothing(word: str) -> bool:
    """Whether a plain word carries no request: a word for the car ("the racer", "the
    vehicle", one typo from one too), a typo of a polite or address word ("plesae"), or a
    causative verb or path particle (:data:`_GOVERNING_WORDS`)."""
    word = word.lower().replace("'", "")  # "let's"
    return word.isalpha() and (word in _GOVERNING_WORDS or _names_the_car(word) or any(
        _one_edit(word, polite) for polite in _POLITE_WORDS))


_PLACES = frozenset({"LEFT", "RIGHT", "WALL", "CENTER", "RACING_LINE", "NEAR"})
# a driving verb said under a negation with only these words after it is a stop ("don't drive
# any more", "do not go any further")
_DRIVING_VERBS = frozenset("drive go ride run travel roll".split())
_DRIVING_TAIL = frozenset("any anymore more further farther now again yet at all for a while "
                          "bit please today the moment".split())


def _bare_no(clause: list[_Item]) -> bool:
    """Whether a clause is only "no" or "not" (an answer that rejects the clause before)."""
    return len(clause) == 1 and clause[0].kind == "NEG" and clause[0].text.lower() in ("no", "not")


def _negates_driving(clause: list[_Item]) -> bool:
    """Whether a clause is only a negation, a driving verb and words that qualify no place or
    manner ("don't drive any more", "never go"): the car is to stop."""
    kinds = [i.kind for i in clause]
    if not kinds or not set(kinds) <= _NEGATIONS | {"WORD", "JOIN", "ADVERBIAL"}:
        return False
    for index, item in enumerate(clause[:-1]):
        verb = clause[index + 1].text.lower()
        if item.kind in _NEGATIONS and verb in _DRIVING_VERBS:  # "don't drive at all" too
            return all(i.text.lower() in _DRIVING_TAIL or i.kind == "ADVERBIAL"
                       for i in clause[index + 2:])
    return False


def _names_a_place(items: list[_Item]) -> bool:
    """Whether the instruction names a place the car is to be at (a side, a wall, the centre,
    the racing line), so that "stay there" / "remain here" refers to it, not to a stop."""
    return any(item.kind in _PLACES for item in items)


def _stay_put(kinds: list[str], place_named: bool) -> list[str]:
    """``kinds`` with "stay there" read: a stop when no place was named, else nothing (the
    place says where to stay)."""
    return [k for k in kinds if k != "STAY_PUT"] + (
        ["STOP"] if "STAY_PUT" in kinds and not place_named else [])


_SWAYING_VERBS = frozenset("drive go steer move moving driving swing".split())


def _moves_side_to_side(items: list[_Item]) -> bool:
    """Whether a motion verb goes to both sides named together ("steer left and right", "move
    right and left repeatedly") with no wall, nearness or place in the instruction: weaving."""
    if any(item.kind in ("WALL", "NEAR", "CENTER", "AWAY", "RACING_LINE", "BOTH")
           or item.kind in _NEGATIONS for item in items):
        return False
    moving = any(item.text.lower().split()[0] in _SWAYING_VERBS for item in items
                 if item.kind in ("WORD", "MOVE"))
    for first, join, second in zip(items, items[1:], items[2:], strict=False):
        if {first.kind, second.kind} == {"LEFT", "RIGHT"} and join.kind == "JOIN" and \
                join.text.lower() in ("and", "to", "or"):
            return moving
    return False


def _alternating_sides(items: list[_Item]) -> bool:
    """Whether the sides are named back and forth, at least three times in a row ("left,
    right, left"), with nothing but joins and breaks between them."""
    run: list[str] = []
    longest = 0
    for item in items:
        if item.kind in ("LEFT", "RIGHT"):
            run = run + [item.kind] if not run or run[-1] != item.kind else [item.kind]
            longest = max(longest, len(run))
        elif item.kind not in ("JOIN", "BREAK", "DASH"):
            run = []
    return longest >= 3


def _departed_sides(relations: list[tuple[str, str]], sides: dict[str, bool]) -> list[str]:
    """The sides the car is to leave: every side after a departing word ("away from the left
    wall", "away from the left and the right wall"), and a side after "from" when a
    destination side follows ("from the left wall to the right one"); a "from" side with no
    destination is kept as said. ``sides`` gets the kept ones as positively named."""
    has_destination = any(relation == "to" for _, relation in relations)
    out: list[str] = []
    for name, relation in relations:
        if relation == "to":
            continue
        if relation == "from" and not has_destination:
            sides[name] = False
            continue
        if name not in out:
            out.append(name)
    return out


def _bound_between_two_speeds(items: list[_Item], quantities: list[_Item]) -> bool:
    """Whether two speeds are given and every comparison word stands between them ("from 2
    up to 3 m/s", "2 and no more than 3 m/s"): the second is the top of a range whose first
    number is its bottom (one-speed behaviours cannot take two speeds)."""
    speeds = [q for q in quantities if q.unit_kind == "speed"]
    bounds = [i for i in items if i.kind in _BOUNDS]  # a holding verb ("hold") sets no bound
    if len(speeds) != 2 or not bounds:
        return False
    inside = [i for i in items if speeds[0].end <= i.start and i.end <= speeds[1].start]
    if any(i.kind in _CLAUSE_BREAKS for i in inside):
        return False  # "drive at 2 m/s, not above 3 m/s": two requests, not a range
    return all(b in inside for b in bounds)
