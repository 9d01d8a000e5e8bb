"""A small grammar syntax tree rendered as llama.cpp GBNF, plus bounded number and string rules.

Both compilers (JSON schema → grammar, lark → grammar) build this tree; ``Grammar.to_gbnf``
writes the text llama.cpp's grammar sampler reads. ``to_regex`` renders the same language as a
Python regular expression; it exists only so tests can check which strings a rule accepts
(model output is never parsed with it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "Node",
    "Lit",
    "Cls",
    "Seq",
    "Alt",
    "Rep",
    "Ref",
    "Grammar",
    "EMPTY",
    "gbnf_literal",
    "int_range",
    "decimal_range",
    "bounded_string",
    "JSON_STRING_CHAR",
    "repeat_suffix",
]


class Node:
    """A grammar expression."""


@dataclass(frozen=True)
class Lit(Node):
    """An exact string."""

    text: str


@dataclass(frozen=True)
class Cls(Node):
    """One character from inclusive ranges ``(first, last)``; ``negated`` inverts the set."""

    ranges: tuple[tuple[str, str], ...]
    negated: bool = False


@dataclass(frozen=True)
class Seq(Node):
    items: tuple[Node, ...]


@dataclass(frozen=True)
class Alt(Node):
    items: tuple[Node, ...]


@dataclass(frozen=True)
class Rep(Node):
    """``item`` repeated ``low`` to ``high`` times (``high`` None: unbounded)."""

    item: Node
    low: int
    high: int | None


@dataclass(frozen=True)
class Ref(Node):
    """A reference to a named rule."""

    name: str


EMPTY = Lit("")


def seq(*items: Node) -> Node:
    """Sequence, flattening nested sequences and dropping empty literals."""
    flat: list[Node] = []
    for item in items:
        if isinstance(item, Seq):
            flat.extend(item.items)
        elif item != EMPTY:
            flat.append(item)
    if not flat:
        return EMPTY
    return flat[0] if len(flat) == 1 else Seq(tuple(flat))


def alt(*items: Node) -> Node:
    """Alternation, flattening nested alternations and removing duplicates."""
    flat: list[Node] = []
    for item in items:
        for sub in item.items if isinstance(item, Alt) else (item,):
            if sub not in flat:
                flat.append(sub)
    if not flat:
        raise ValueError("an alternation needs at least one branch")
    return flat[0] if len(flat) == 1 else Alt(tuple(flat))


def opt(item: Node) -> Node:
    return Rep(item, 0, 1)


# ----------------------------------------------------------------------------- rendering

_GBNF_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\r": "\\r", "\t": "\\t"}
_CLASS_ESCAPES = {"]": "\\]", "\\": "\\\\", "-": "\\-", "^": "\\^", "[": "\\[", "\n": "\\n",
                  "\r": "\\r", "\t": "\\t"}


def gbnf_literal(text: str) -> str:
    """``text`` as a quoted GBNF string literal."""
    out = []
    for ch in text:
        if ch in _GBNF_ESCAPES:
            out.append(_GBNF_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\x{ord(ch):02X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _class_char(ch: str) -> str:
    if ch in _CLASS_ESCAPES:
        return _CLASS_ESCAPES[ch]
    if ord(ch) < 0x20 or ord(ch) == 0x7F:
        return f"\\x{ord(ch):02X}"
    return ch


def _gbnf(node: Node, parent_binds: bool = False) -> str:
    if isinstance(node, Lit):
        return gbnf_literal(node.text)
    if isinstance(node, Ref):
        return node.name
    if isinstance(node, Cls):
        body = "".join(
            _class_char(a) if a == b else f"{_class_char(a)}-{_class_char(b)}"
            for a, b in node.ranges
        )
        return "[" + ("^" if node.negated else "") + body + "]"
    if isinstance(node, Seq):
        text = " ".join(_gbnf(i, True) for i in node.items)
        return f"({text})" if parent_binds else text
    if isinstance(node, Alt):
        text = " | ".join(_gbnf(i) for i in node.items)
        return f"({text})" if parent_binds else text
    if isinstance(node, Rep):
        inner = _gbnf(node.item, True)
        if isinstance(node.item, Seq | Alt):
            inner = inner if inner.startswith("(") else f"({inner})"
        return inner + repeat_suffix(node.low, node.high)
    raise TypeError(f"unknown grammar node {node!r}")


def repeat_suffix(low: int, high: int | None) -> str:
    """``? * + {n} {n,} {n,m}``: the repeat operator GBNF and llguidance's lark both read."""
    if (low, high) == (0, 1):
        return "?"
    if (low, high) == (0, None):
        return "*"
    if (low, high) == (1, None):
        return "+"
    if high is None:
        return f"{{{low},}}"
    return f"{{{low}}}" if low == high else f"{{{low},{high}}}"


def _regex_char(ch: str) -> str:
    return "\\" + ch if ch in "\\]^-[" else ch


def _regex(node: Node, rules: dict[str, Node], depth: int) -> str:
    import re

    if depth > 50:
        raise ValueError("grammar recursion too deep to render as a regular expression")
    if isinstance(node, Lit):
        return re.escape(node.text)
    if isinstance(node, Ref):
        return "(?:" + _regex(rules[node.name], rules, depth + 1) + ")"
    if isinstance(node, Cls):
        body = "".join(
            _regex_char(a) if a == b else f"{_regex_char(a)}-{_regex_char(b)}"
            for a, b in node.ranges
        )
        return "[" + ("^" if node.negated else "") + body + "]"
    if isinstance(node, Seq):
        return "".join("(?:" + _regex(i, rules, depth) + ")" for i in node.items)
    if isinstance(node, Alt):
        return "(?:" + "|".join(_regex(i, rules, depth) for i in node.items) + ")"
    if isinstance(node, Rep):
        inner = "(?:" + _regex(node.item, rules, depth) + ")"
        high = "" if node.high is None else str(node.high)
        return f"{inner}{{{node.low},{high}}}"
    raise TypeError(f"unknown grammar node {node!r}")


def _longest(node: Node, rules: dict[str, Node], depth: int) -> int | None:
    if depth > 50:
        return None  # recursive rules: no finite bound
    if isinstance(node, Lit):
        return len(node.text)
    if isinstance(node, Cls):
        return 1
    if isinstance(node, Ref):
        return _longest(rules[node.name], rules, depth + 1)
    if isinstance(node, Seq | Alt):
        parts = [_longest(i, rules, depth) for i in node.items]
        if any(p is None for p in parts):
            return None
        return sum(parts) if isinstance(node, Seq) else max(parts)  # type: ignore[arg-type]
    if isinstance(node, Rep):
        inner = _longest(node.item, rules, depth)
        if inner is None or node.high is None:
            return None if inner != 0 else 0
        return inner * node.high
    raise TypeError(f"unknown grammar node {node!r}")


@dataclass
class Grammar:
    """Named rules; ``root`` is where generation starts."""

    rules: dict[str, Node] = field(default_factory=dict)

    def add(self, hint: str, body: Node) -> Ref:
        """Add a rule named after ``hint`` (made unique and GBNF-safe) unless it exists."""
        for name, existing in self.rules.items():
            if existing == body and name != "root":
                return Ref(name)
        base = "".join(c if c.isalnum() else "-" for c in hint.lower()).strip("-") or "r"
        if base[0].isdigit():
            base = "r-" + base
        name, n = base, 1
        while name in self.rules or name == "root":
            n += 1
            name = f"{base}-{n}"
        self.rules[name] = body
        return Ref(name)

    def to_gbnf(self) -> str:
        if "root" not in self.rules:
            raise ValueError("grammar has no root rule")
        order = ["root"] + sorted(n for n in self.rules if n != "root")
        return "\n".join(f"{n} ::= {_gbnf(self.rules[n])}" for n in order) + "\n"

    def longest(self, rule: str = "root") -> int | None:
        """Characters in the longest string ``rule`` accepts (None when unbounded).

        A token holds at least one character, so this also bounds the output tokens: a
        ``max_tokens`` at least this large can never cut a constrained answer short.
        """
        return _longest(self.rules[rule], self.rules, 0)

    def to_regex(self, rule: str = "root") -> str:
        """The language of ``rule`` as a Python regex (tests only; rules must not recurse)."""
        return _regex(self.rules[rule], self.rules, 0)


# ----------------------------------------------------------------------------- numbers

_DIGIT = Cls((("0", "9"),))


def _digits(low: int, high: int) -> Node:
    if low == high:
        return Lit(str(low))
    if (low, high) == (0, 9):
        return _DIGIT
    return Cls(((str(low), str(high)),))


def _any_digits(count: int) -> Node:
    return _DIGIT if count == 1 else Rep(_DIGIT, count, count)


def _fixed_width(low: int, high: int, width: int) -> Node | None:
    """Digit strings of exactly ``width`` digits (leading zeros allowed) valued in [low, high]."""
    top = 10**width - 1
    low, high = max(low, 0), min(high, top)
    if low > high:
        return None
    if width == 1:
        return _digits(low, high)
    step = 10 ** (width - 1)
    dl, rl = divmod(low, step)
    dh, rh = divmod(high, step)
    if rl == 0 and rh == step - 1:
        return seq(_digits(dl, dh), _any_digits(width - 1))
    if dl == dh:
        rest = _fixed_width(rl, rh, width - 1)
        return seq(Lit(str(dl)), rest) if rest is not None else None
    branches: list[Node] = []
    first = _fixed_width(rl, step - 1, width - 1)
    if first is not None:
        branches.append(seq(Lit(str(dl)), first))
    if dh - dl >= 2:
        branches.append(seq(_digits(dl + 1, dh - 1), _any_digits(width - 1)))
    last = _fixed_width(0, rh, width - 1)
    if last is not None:
        branches.append(seq(Lit(str(dh)), last))
    return alt(*branches)


def int_range(low: int, high: int) -> Node:
    """Non-negative integers in [low, high] written without leading zeros."""
    if low < 0 or low > high:
        raise ValueError(f"bad integer range [{low}, {high}]")
    branches: list[Node] = []
    for width in range(len(str(low)), len(str(high)) + 1):
        first = 0 if width == 1 else 10 ** (width - 1)
        node = _fixed_width(max(low, first), min(high, 10**width - 1), width)
        if node is not None:
            branches.append(node)
    return alt(*branches)


def _fraction(low: int, high: int, decimals: int) -> Node | None:
    """'.' and 1..decimals digits whose value, scaled by 10**decimals, lies in [low, high]."""
    branches: list[Node] = []
    for width in range(1, decimals + 1):
        unit = 10 ** (decimals - width)
        node = _fixed_width(math.ceil(low / unit), high // unit, width)
        if node is not None:
            branches.append(node)
    return seq(Lit("."), alt(*branches)) if branches else None


def _magnitude(low: int, high: int, decimals: int) -> Node:
    """Unsigned decimals k / 10**decimals for scaled k in [low, high] (0 <= low <= high)."""
    scale = 10**decimals
    ia, fa = divmod(low, scale)
    ib, fb = divmod(high, scale)
    branches: list[Node] = []
    if ia == ib:
        frac = _fraction(fa, fb, decimals)
        if fa == 0:
            branches.append(seq(Lit(str(ia)), opt(frac)) if frac is not None else Lit(str(ia)))
        elif frac is not None:
            branches.append(seq(Lit(str(ia)), frac))
        return alt(*branches)
    head = _fraction(fa, scale - 1, decimals)
    if fa == 0:
        branches.append(seq(Lit(str(ia)), opt(head)) if head is not None else Lit(str(ia)))
    elif head is not None:
        branches.append(seq(Lit(str(ia)), head))
    if ib - ia >= 2:
        middle = _fraction(0, scale - 1, decimals)
        branches.append(seq(int_range(ia + 1, ib - 1), opt(middle)))  # type: ignore[arg-type]
    tail = _fraction(0, fb, decimals)
    branches.append(seq(Lit(str(ib)), opt(tail)) if tail is not None else Lit(str(ib)))
    return alt(*branches)


def decimal_range(low: float, high: float, decimals: int = 2) -> Node:
    """JSON numbers in [low, high] with at most ``decimals`` fraction digits.

    Every string the rule accepts parses to a value inside the range, so a pydantic model with
    the same ``ge``/``le`` bounds always validates what the grammar lets through.
    """
    if not (math.isfinite(low) and math.isfinite(high)) or low > high:
        raise ValueError(f"bad number range [{low}, {high}]")
    scale = 10**decimals
    a = math.ceil(round(low * scale, 6))
    b = math.floor(round(high * scale, 6))
    if a > b:
        raise ValueError(f"[{low}, {high}] holds no number with {decimals} decimals")
    branches: list[Node] = []
    if b >= 0:
        branches.append(_magnitude(max(a, 0), b, decimals))
    if a < 0:
        branches.append(seq(Lit("-"), _magnitude(max(-b, 1), -a, decimals)))
    return alt(*branches)


# ----------------------------------------------------------------------------- strings

JSON_STRING_CHAR = Cls(((" ", "!"), ("#", "["), ("]", "~")))
"""Printable ASCII except the quote and the backslash: always valid inside a JSON string."""


def bounded_string(min_length: int, max_length: int) -> Node:
    """A JSON string literal with ``min_length``..``max_length`` plain characters."""
    if min_length < 0 or max_length < min_length:
        raise ValueError(f"bad string length range [{min_length}, {max_length}]")
    return seq(Lit('"'), Rep(JSON_STRING_CHAR, min_length, max_length), Lit('"'))
