"""Translate ``grammars/*.lark`` into the grammar tree (→ llama.cpp GBNF); lark does the parsing.

lark's own grammar loader (``lark.load_grammar.GrammarBuilder``) reads the file, resolves
``%import`` and returns every rule and terminal as an EBNF tree; this module only maps that tree
onto ``gbnf`` nodes. String literals are decoded by lark; the regular expressions of terminals
are read by Python's own regex parser (``re._parser``) and mapped to character classes,
sequences, alternations and bounded repeats. The rule ``start`` becomes the GBNF root.

What has no exact GBNF counterpart is refused with ConstraintUnsupported: ``%ignore`` (the output
must be byte-exact), case-insensitive or flagged literals, templates, anchors and look-arounds,
negated character categories.
"""

from __future__ import annotations

import json
import re
import re._constants as sre_c  # the stdlib regex parser's opcodes
import re._parser as sre_parse  # the stdlib regex parser (what ``re.compile`` itself uses)
from functools import lru_cache
from typing import Any

from lark import Lark, Token, Tree
from lark.exceptions import LarkError
from lark.grammar import NonTerminal, Terminal
from lark.load_grammar import GrammarBuilder, PatternRE, PatternStr, _literal_to_pattern

from .errors import ConstraintUnsupported
from .gbnf import EMPTY, Alt, Cls, Grammar, Lit, Node, Ref, Rep, Seq, alt, opt, repeat_suffix, seq

__all__ = ["lark_to_grammar", "lark_to_gbnf", "lark_parser", "gbnf_rule_name", "grammar_to_lark"]


def gbnf_rule_name(name: str) -> str:
    """GBNF name of a lark rule or terminal (``start`` → ``root``, ``CHAR`` → ``t-char``)."""
    if name == "start":
        return "root"
    bare = name.strip("_").replace("__", "-").replace("_", "-")
    return ("t-" + bare.lower()) if name.lstrip("_")[:1].isupper() else bare


@lru_cache(maxsize=32)
def lark_parser(text: str) -> Lark:
    """lark's own parser of the grammar (Earley), to check outputs against the source."""
    return Lark(text, start="start", parser="earley")


def lark_to_grammar(text: str) -> Grammar:
    """Translate a lark grammar (with a ``start`` rule) into the grammar tree."""
    builder = GrammarBuilder()
    try:
        builder.load_grammar(text, "<grammar>")
        loaded = builder.build()
        builder.validate()
    except LarkError as exc:
        raise ConstraintUnsupported(f"lark cannot load the grammar: {exc}") from None
    if loaded.ignore:
        raise ConstraintUnsupported(
            "%ignore has no exact GBNF counterpart (the output must be byte-exact)")
    grammar = Grammar()
    for name, params, tree, _options in loaded.rule_defs:
        if params:
            raise ConstraintUnsupported(f"rule {name}: templates are not supported")
        grammar.rules[gbnf_rule_name(name)] = _expansions(tree, name)
    for name, (tree, _priority) in loaded.term_defs:
        grammar.rules[gbnf_rule_name(name)] = _expansions(tree, name)
    if "root" not in grammar.rules:
        raise ConstraintUnsupported("the lark grammar has no 'start' rule")
    return grammar


def lark_to_gbnf(text: str) -> str:
    """GBNF text of a lark grammar."""
    return lark_to_grammar(text).to_gbnf()


# ----------------------------------------------------------------------------- lark tree


def _expansions(tree: Any, where: str) -> Node:
    """A node of lark's EBNF tree (expansions / expansion / alias / expr / maybe / value)."""
    if isinstance(tree, NonTerminal | Terminal):
        return Ref(gbnf_rule_name(tree.name))
    if isinstance(tree, Token):
        return _literal(tree, where)
    if not isinstance(tree, Tree):
        raise ConstraintUnsupported(f"{where}: unexpected grammar element {tree!r}")
    kind, kids = tree.data, tree.children
    if kind == "expansions":
        return alt(*(_expansions(k, where) for k in kids))
    if kind == "expansion":
        return seq(*(_expansions(k, where) for k in kids))
    if kind == "alias":  # ``-> name`` only names the tree node; the language is the same
        return _expansions(kids[0], where)
    if kind == "maybe":
        return opt(_expansions(kids[0], where))
    if kind == "expr":
        return _expr(kids, where)
    if kind in ("value", "literal"):
        if len(kids) != 1:
            raise ConstraintUnsupported(f"{where}: unexpected {kind} {tree}")
        return _expansions(kids[0], where)
    if kind == "range":
        first, last = (_literal_text(k, where) for k in kids)
        if len(first) != 1 or len(last) != 1:
            raise ConstraintUnsupported(f"{where}: a range needs single characters")
        return Cls(((first, last),))
    raise ConstraintUnsupported(f"{where}: lark construct {kind!r} is not supported")


def _expr(kids: list[Any], where: str) -> Node:
    item = _expansions(kids[0], where)
    op = str(kids[1])
    if op == "?":
        return opt(item)
    if op == "*":
        return Rep(item, 0, None)
    if op == "+":
        return Rep(item, 1, None)
    if op == "~":
        low = int(kids[2])
        high = int(kids[3]) if len(kids) > 3 else low
        if high < low:
            raise ConstraintUnsupported(f"{where}: repetition {low}..{high} is empty")
        return Rep(item, low, high)
    raise ConstraintUnsupported(f"{where}: operator {op!r} is not supported")


def _pattern(token: Token, where: str) -> PatternStr | PatternRE:
    try:
        pattern = _literal_to_pattern(token)
    except LarkError as exc:
        raise ConstraintUnsupported(f"{where}: {exc}") from None
    if pattern.flags:
        raise ConstraintUnsupported(
            f"{where}: flagged literal {token} ({''.join(pattern.flags)}) is not supported")
    return pattern


def _literal_text(token: Any, where: str) -> str:
    pattern = _pattern(token, where) if isinstance(token, Token) else None
    if not isinstance(pattern, PatternStr):
        raise ConstraintUnsupported(f"{where}: expected a string literal, got {token!r}")
    return pattern.value


def _literal(token: Token, where: str) -> Node:
    pattern = _pattern(token, where)
    if isinstance(pattern, PatternStr):
        return Lit(pattern.value)
    try:
        parsed = sre_parse.parse(pattern.value)
    except re.error as exc:
        raise ConstraintUnsupported(f"{where}: bad regular expression {token}: {exc}") from None
    return _regex(list(parsed), where)


# ----------------------------------------------------------------------------- regexps

_CATEGORIES = {
    sre_c.CATEGORY_DIGIT: (("0", "9"),),
    sre_c.CATEGORY_WORD: (("0", "9"), ("A", "Z"), ("_", "_"), ("a", "z")),  # ASCII part of \w
    sre_c.CATEGORY_SPACE: ((" ", " "), ("\t", "\r")),
}


def _regex(items: list[tuple[Any, Any]], where: str) -> Node:
    return seq(*(_regex_item(op, arg, where) for op, arg in items))


def _regex_item(op: Any, arg: Any, where: str) -> Node:
    if op == sre_c.LITERAL:
        return Lit(chr(arg))
    if op == sre_c.NOT_LITERAL:
        return Cls(((chr(arg), chr(arg)),), negated=True)
    if op == sre_c.ANY:
        return Cls((("\n", "\n"),), negated=True)
    if op == sre_c.IN:
        return _char_class(arg, where)
    if op in (sre_c.MAX_REPEAT, sre_c.MIN_REPEAT, sre_c.POSSESSIVE_REPEAT):
        low, high, sub = arg
        return Rep(_regex(list(sub), where), low, None if high == sre_c.MAXREPEAT else high)
    if op == sre_c.SUBPATTERN:
        _group, add_flags, del_flags, sub = arg
        if add_flags or del_flags:
            raise ConstraintUnsupported(f"{where}: inline regex flags are not supported")
        return _regex(list(sub), where)
    if op == sre_c.BRANCH:
        return alt(*(_regex(list(branch), where) for branch in arg[1]))
    raise ConstraintUnsupported(f"{where}: regex construct {op} has no GBNF counterpart")


def _char_class(items: list[tuple[Any, Any]], where: str) -> Cls:
    negated = False
    ranges: list[tuple[str, str]] = []
    for op, arg in items:
        if op == sre_c.NEGATE:
            negated = True
        elif op == sre_c.LITERAL:
            ranges.append((chr(arg), chr(arg)))
        elif op == sre_c.RANGE:
            ranges.append((chr(arg[0]), chr(arg[1])))
        elif op == sre_c.CATEGORY and arg in _CATEGORIES:
            ranges.extend(_CATEGORIES[arg])
        else:
            raise ConstraintUnsupported(f"{where}: character class item {op} {arg} is not "
                                        "supported")
    if not ranges:
        raise ConstraintUnsupported(f"{where}: empty character class")
    if negated and any(op == sre_c.CATEGORY for op, _ in items):
        # [^\w] would admit non-ASCII word characters that Python's \w refuses
        raise ConstraintUnsupported(f"{where}: negated character categories are not supported")
    return Cls(tuple(ranges), negated)


# ----------------------------------------------------------------------------- tree → lark


def grammar_to_lark(grammar: Grammar) -> str:
    """The grammar tree as lark text in the dialect llguidance reads (``x{m,n}`` repeats), so
    that outlines' CFG engine holds the output to exactly the language llama.cpp gets."""
    order = ["root"] + sorted(n for n in grammar.rules if n != "root")
    return "\n".join(f"{_lark_name(n)}: {_lark(grammar.rules[n], False)}" for n in order) + "\n"


def _lark_name(name: str) -> str:
    return "start" if name == "root" else name.replace("-", "_")


def _lark_class_char(ch: str) -> str:
    if ch in "\\]^-[/":
        return "\\" + ch
    if ord(ch) < 0x20 or ord(ch) == 0x7F:
        return f"\\x{ord(ch):02x}"
    return ch


def _lark(node: Node, binds: bool) -> str:
    if isinstance(node, Lit):
        return json.dumps(node.text) if node.text else "\"\""
    if isinstance(node, Ref):
        return _lark_name(node.name)
    if isinstance(node, Cls):
        body = "".join(_lark_class_char(a) if a == b else
                       f"{_lark_class_char(a)}-{_lark_class_char(b)}" for a, b in node.ranges)
        return "/[" + ("^" if node.negated else "") + body + "]/"
    if isinstance(node, Seq):
        text = " ".join(_lark(i, True) for i in node.items)
        return f"({text})" if binds else text
    if isinstance(node, Alt):
        items = [i for i in node.items if i != EMPTY]
        text = " | ".join(_lark(i, False) for i in items)
        if len(items) < len(node.items):
            return f"({text})?"
        return f"({text})" if binds else text
    if isinstance(node, Rep):
        return _lark(node.item, True) + repeat_suffix(node.low, node.high)
    raise TypeError(f"unknown grammar node {node!r}")
