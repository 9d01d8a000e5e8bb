"""Plain-text helpers over instructions: content words for retrieval, and the legacy number
scan (the decision stage takes numbers from the parsed slots, :mod:`.instruction`)."""

from __future__ import annotations

__all__ = ["numbers_in", "content_words", "json_number"]

# words that say nothing about which behaviour is meant (overlap on them is ignored)
_FILLER = frozenset(
    "the a an to of on in at and or is be it its your you car drive driving keep stay go "
    "please than with for by from as like just m s mps".split()
)

_NUMBER_WORDS = {
    "zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
    "eight": 8, "nine": 9, "ten": 10, "half": 0.5,
}


def json_number(value: float) -> int | float:
    """A number as a JSON answer writes it: whole values as integers (3, not 3.0)."""
    return int(value) if float(value).is_integer() and abs(value) < 1e15 else float(value)


def numbers_in(text: str) -> list[float]:
    """The numbers written in an instruction, in order and without repeats.

    Digits with an optional sign and decimal point (``-1``, ``4.5``, ``3m/s``) and the number
    words zero…ten. A ``-`` between two numbers ("2-4 m/s") is a range, not a sign.
    """
    found: list[float] = []
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        signed = ch in "+-" and i + 1 < n and (text[i + 1].isdigit() or text[i + 1] == ".")
        after_number = i > 0 and (text[i - 1].isdigit() or text[i - 1].isalpha())
        starts = ch.isdigit() or (ch == "." and i + 1 < n and text[i + 1].isdigit())
        if starts or (signed and not after_number):
            j = i + 1 if signed else i
            seen_dot = False
            while j < n and (text[j].isdigit() or (text[j] == "." and not seen_dot
                                                   and j + 1 < n and text[j + 1].isdigit())):
                seen_dot = seen_dot or text[j] == "."
                j += 1
            value = float(text[i:j])
            if value not in found:
                found.append(value)
            i = j
            continue
        if ch.isalpha() and (i == 0 or not text[i - 1].isalpha()):
            j = i
            while j < n and text[j].isalpha():
                j += 1
            word = text[i:j].lower()
            if word in _NUMBER_WORDS and float(_NUMBER_WORDS[word]) not in found:
                found.append(float(_NUMBER_WORDS[word]))
            i = j
            continue
        i += 1
    return found


def content_words(text: str) -> frozenset[str]:
    """Lower-case words of a text that carry meaning: no filler words, no numbers, crude
    plural folding, and "don't"/"do not"/"no" all become "not"."""
    out = set()
    cleaned = "".join(c.lower() if c.isalnum() or c == "'" else " " for c in text)
    for word in cleaned.split():
        word = word.replace("'", "")
        if word in ("dont", "not", "no", "never"):
            word = "not"
        if word in _FILLER or any(ch.isdigit() for ch in word):
            continue
        if len(word) > 4 and word.endswith("s") and not word.endswith("ss"):
            word = word[:-1]
        out.add(word)
    return frozenset(out)
