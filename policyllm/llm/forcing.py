"""Forced text of a grammar: what must come next, whatever the model would pick.

Much of a constrained answer is fixed by the grammar (``{"adhering":`` at the start, the whole
rest of the decision once ``true`` is chosen). Generating those characters one decode step at a
time wastes the model's time; the llama.cpp backend instead evaluates the forced text as one
batch, like a prompt, and samples only where the grammar leaves a choice.

The matcher follows the text with Brzozowski derivatives of the grammar tree (our output
grammars are regular: rules refer to rules but never to themselves).
"""

from __future__ import annotations

from dataclasses import dataclass

from .gbnf import Alt, Cls, Grammar, Lit, Node, Ref, Rep, Seq

__all__ = ["ForcedText", "NOTHING"]


@dataclass(frozen=True)
class _Nothing(Node):
    """Matches no string at all."""


NOTHING = _Nothing()
_EPS = Lit("")


def _seq(items: list[Node]) -> Node:
    flat: list[Node] = []
    for item in items:
        if item == NOTHING:
            return NOTHING
        if isinstance(item, Seq):
            flat.extend(item.items)
        elif item != _EPS:
            flat.append(item)
    if not flat:
        return _EPS
    return flat[0] if len(flat) == 1 else Seq(tuple(flat))


def _alt(items: list[Node]) -> Node:
    flat: list[Node] = []
    for item in items:
        for sub in item.items if isinstance(item, Alt) else (item,):
            if sub != NOTHING and sub not in flat:
                flat.append(sub)
    if not flat:
        return NOTHING
    return flat[0] if len(flat) == 1 else Alt(tuple(flat))


def _in_class(cls: Cls, ch: str) -> bool:
    inside = any(a <= ch <= b for a, b in cls.ranges)
    return inside != cls.negated


class ForcedText:
    """Follows generated text through a grammar and tells what text is forced next."""

    def __init__(self, grammar: Grammar, rule: str = "root") -> None:
        self.rules = grammar.rules
        self.state: Node = Ref(rule)
        self._nullable: dict[str, bool] = {}

    @property
    def failed(self) -> bool:
        """True when the text seen so far is outside the grammar."""
        return self.state == NOTHING

    # ------------------------------------------------------------------ analysis
    def _resolve(self, node: Node, depth: int = 0) -> Node:
        while isinstance(node, Ref):
            node = self.rules[node.name]
            depth += 1
            if depth > 100:
                raise RecursionError("recursive grammar")
        return node

    def nullable(self, node: Node, depth: int = 0) -> bool:
        if depth > 100:
            raise RecursionError("recursive grammar")
        if isinstance(node, Ref):
            if node.name not in self._nullable:
                self._nullable[node.name] = self.nullable(self.rules[node.name], depth + 1)
            return self._nullable[node.name]
        if isinstance(node, Lit):
            return node.text == ""
        if isinstance(node, Cls | _Nothing):
            return False
        if isinstance(node, Seq):
            return all(self.nullable(i, depth) for i in node.items)
        if isinstance(node, Alt):
            return any(self.nullable(i, depth) for i in node.items)
        if isinstance(node, Rep):
            return node.low == 0 or self.nullable(node.item, depth)
        raise TypeError(f"unknown grammar node {node!r}")

    def _first(self, node: Node, depth: int = 0) -> set[str] | None:
        """The possible first characters; None when there are many (a class with a range)."""
        if depth > 100:
            raise RecursionError("recursive grammar")
        node = self._resolve(node)
        if isinstance(node, Lit):
            return {node.text[0]} if node.text else set()
        if isinstance(node, _Nothing):
            return set()
        if isinstance(node, Cls):
            if node.negated or any(a != b for a, b in node.ranges):
                return None
            return {a for a, _ in node.ranges}
        if isinstance(node, Seq):
            out: set[str] = set()
            for item in node.items:
                part = self._first(item, depth + 1)
                if part is None:
                    return None
                out |= part
                if not self.nullable(item):
                    break
            return out
        if isinstance(node, Alt):
            out = set()
            for item in node.items:
                part = self._first(item, depth + 1)
                if part is None:
                    return None
                out |= part
            return out
        if isinstance(node, Rep):
            return set() if node.high == 0 else self._first(node.item, depth + 1)
        raise TypeError(f"unknown grammar node {node!r}")

    # ------------------------------------------------------------------ derivatives
    def _derive(self, node: Node, ch: str, depth: int = 0) -> Node:
        if depth > 200:
            raise RecursionError("grammar too deep")
        node = self._resolve(node)
        if isinstance(node, Lit):
            return Lit(node.text[1:]) if node.text[:1] == ch else NOTHING
        if isinstance(node, Cls):
            return _EPS if _in_class(node, ch) else NOTHING
        if isinstance(node, _Nothing):
            return NOTHING
        if isinstance(node, Seq):
            head, rest = node.items[0], list(node.items[1:])
            branches = [_seq([self._derive(head, ch, depth + 1), *rest])]
            if self.nullable(head):
                branches.append(self._derive(_seq(rest), ch, depth + 1))
            return _alt(branches)
        if isinstance(node, Alt):
            return _alt([self._derive(i, ch, depth + 1) for i in node.items])
        if isinstance(node, Rep):
            if node.high == 0:
                return NOTHING
            rest = Rep(node.item, max(node.low - 1, 0),
                       None if node.high is None else node.high - 1)
            tail: Node = _EPS if rest.high == 0 else rest
            return _seq([self._derive(node.item, ch, depth + 1), tail])
        raise TypeError(f"unknown grammar node {node!r}")

    # ------------------------------------------------------------------ use
    def feed(self, text: str) -> None:
        """Advance past generated ``text``."""
        for ch in text:
            if self.state == NOTHING:
                return
            self.state = self._derive(self.state, ch)

    def complete(self) -> bool:
        """True when the text so far is a whole answer that cannot go on."""
        return self.nullable(self.state) and self._first(self.state) == set()

    def forced(self, limit: int = 256) -> str:
        """The characters that must come next (empty where the model has a choice)."""
        out: list[str] = []
        state = self.state
        while len(out) < limit and state != NOTHING and not self.nullable(state):
            first = self._first(state)
            if first is None or len(first) != 1:
                break
            ch = next(iter(first))
            out.append(ch)
            state = self._derive(state, ch)
        return "".join(out)
