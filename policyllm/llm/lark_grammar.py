"""Translate the lark-syntax grammars in ``grammars/*.lark`` into the grammar tree (→ GBNF).

The .lark files are the readable source; llama.cpp's sampler needs GBNF, so the subset of lark
our grammars use is translated here: rules and terminals, string literals, ``"a".."z"`` ranges,
single-character-class regexps (``/[a-z ]/``), grouping ``( )``, optional ``[ ]``, the
operators ``? * +`` and bounded repetition ``item ~ n`` / ``item ~ n..m``. The rule ``start``
becomes the GBNF root. Directives (``%import``, ``%ignore``) and other regexps are rejected with
ConstraintUnsupported, since an ignored-whitespace grammar has no exact GBNF counterpart.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import ConstraintUnsupported
from .gbnf import Cls, Grammar, Lit, Node, Ref, Rep, alt, opt, seq

__all__ = ["lark_to_grammar", "lark_to_gbnf"]


@dataclass(frozen=True)
class _Tok:
    kind: str  # NAME STRING REGEXP NUMBER OP NL
    text: str
    line: int


_OPS = ("..", "->", ":", "|", "(", ")", "[", "]", "?", "*", "+", "~")


def _scan_quoted(src: str, i: int, quote: str, line: int) -> int:
    """Index just past the closing ``quote`` of a literal starting at ``src[i] == quote``."""
    j = i + 1
    while j < len(src):
        if src[j] == "\\":
            j += 2
            continue
        if src[j] == quote:
            return j + 1
        if src[j] == "\n":
            break
        j += 1
    raise ConstraintUnsupported(f"line {line}: unterminated {quote} literal")


def _tokens(src: str) -> list[_Tok]:
    out: list[_Tok] = []
    i, line = 0, 1
    while i < len(src):
        ch = src[i]
        if ch == "\n":
            out.append(_Tok("NL", "\n", line))
            line += 1
            i += 1
        elif ch in " \t\r":
            i += 1
        elif src.startswith("//", i):
            while i < len(src) and src[i] != "\n":
                i += 1
        elif ch == "%":
            raise ConstraintUnsupported(f"line {line}: lark directives (%...) are not supported")
        elif ch == '"':
            j = _scan_quoted(src, i, '"', line)
            if j < len(src) and src[j] == "i":
                raise ConstraintUnsupported(f"line {line}: case-insensitive literals unsupported")
            out.append(_Tok("STRING", src[i:j], line))
            i = j
        elif ch == "/" and not src.startswith("//", i):
            j = _scan_quoted(src, i, "/", line)
            if j < len(src) and src[j].isalpha():
                raise ConstraintUnsupported(f"line {line}: regexp flags are not supported")
            out.append(_Tok("REGEXP", src[i:j], line))
            i = j
        elif ch.isdigit():
            j = i
            while j < len(src) and src[j].isdigit():
                j += 1
            out.append(_Tok("NUMBER", src[i:j], line))
            i = j
        elif ch.isalpha() or ch == "_" or (ch in "?!" and i + 1 < len(src) and
                                           (src[i + 1].isalpha() or src[i + 1] == "_")
                                           and (not out or out[-1].kind == "NL")):
            j = i + 1
            while j < len(src) and (src[j].isalnum() or src[j] == "_"):
                j += 1
            out.append(_Tok("NAME", src[i:j].lstrip("?!"), line))
            i = j
        else:
            op = next((o for o in _OPS if src.startswith(o, i)), None)
            if op is None:
                raise ConstraintUnsupported(f"line {line}: unexpected character {ch!r}")
            out.append(_Tok("OP", op, line))
            i += len(op)
    out.append(_Tok("NL", "\n", line))
    return out


_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "\\": "\\", '"': '"', "/": "/", "'": "'",
            "]": "]", "[": "[", "-": "-", "^": "^", ".": "."}


def _unescape(body: str, line: int) -> list[str]:
    """Characters of a literal body; an escaped char is returned with a leading backslash
    marker so class parsing can tell ``\\-`` from a range dash."""
    out: list[str] = []
    i = 0
    while i < len(body):
        ch = body[i]
        if ch != "\\":
            out.append(ch)
            i += 1
            continue
        if i + 1 >= len(body):
            raise ConstraintUnsupported(f"line {line}: dangling backslash")
        nxt = body[i + 1]
        if nxt == "x":
            out.append("\\" + chr(int(body[i + 2:i + 4], 16)))
            i += 4
        elif nxt == "u":
            out.append("\\" + chr(int(body[i + 2:i + 6], 16)))
            i += 6
        elif nxt in _ESCAPES:
            out.append("\\" + _ESCAPES[nxt])
            i += 2
        else:
            raise ConstraintUnsupported(f"line {line}: unknown escape \\{nxt}")
    return out


def _string(tok: _Tok) -> str:
    return "".join(c[-1] for c in _unescape(tok.text[1:-1], tok.line))


def _regexp_class(tok: _Tok) -> Cls:
    body = _unescape(tok.text[1:-1], tok.line)
    if len(body) < 3 or body[0] != "[" or body[-1] != "]":
        raise ConstraintUnsupported(
            f"line {tok.line}: only single character classes like /[a-z ]/ are supported, "
            f"got {tok.text}"
        )
    items = body[1:-1]
    negated = bool(items) and items[0] == "^"
    if negated:
        items = items[1:]
    ranges: list[tuple[str, str]] = []
    i = 0
    while i < len(items):
        first = items[i][-1]
        if i + 2 < len(items) and items[i + 1] == "-":
            ranges.append((first, items[i + 2][-1]))
            i += 3
        else:
            ranges.append((first, first))
            i += 1
    if not ranges:
        raise ConstraintUnsupported(f"line {tok.line}: empty character class")
    return Cls(tuple(ranges), negated)


def _gbnf_name(name: str) -> str:
    if name == "start":
        return "root"
    if name.isupper() or (name.startswith("_") and name[1:].isupper()):
        return "t-" + name.strip("_").lower().replace("_", "-")
    return name.strip("_").replace("_", "-")


class _Parser:
    def __init__(self, toks: list[_Tok]) -> None:
        self.toks = toks
        self.i = 0

    def peek(self, offset: int = 0) -> _Tok:
        return self.toks[min(self.i + offset, len(self.toks) - 1)]

    def take(self, kind: str, text: str | None = None) -> _Tok:
        tok = self.peek()
        if tok.kind != kind or (text is not None and tok.text != text):
            want = text or kind
            raise ConstraintUnsupported(f"line {tok.line}: expected {want}, got {tok.text!r}")
        self.i += 1
        return tok

    def at_op(self, *ops: str) -> bool:
        tok = self.peek()
        return tok.kind == "OP" and tok.text in ops

    def skip_newlines(self) -> None:
        while self.peek().kind == "NL" and self.i < len(self.toks) - 1:
            self.i += 1

    def definitions(self) -> dict[str, tuple[Node, int]]:
        defs: dict[str, tuple[Node, int]] = {}
        self.skip_newlines()
        while self.i < len(self.toks) - 1:
            name_tok = self.take("NAME")
            self.take("OP", ":")
            body = self.expansions(top=True)
            if name_tok.text in defs:
                raise ConstraintUnsupported(f"line {name_tok.line}: {name_tok.text} defined twice")
            defs[name_tok.text] = (body, name_tok.line)
            self.skip_newlines()
        return defs

    def expansions(self, top: bool = False) -> Node:
        branches = [self.expansion()]
        while True:
            if top and self.peek().kind == "NL":
                # a continuation line starts with '|'
                j = 0
                while self.peek(j).kind == "NL" and self.i + j < len(self.toks) - 1:
                    j += 1
                nxt = self.peek(j)
                if nxt.kind == "OP" and nxt.text == "|":
                    self.i += j
                else:
                    break
            if self.at_op("|"):
                self.i += 1
                branches.append(self.expansion())
            else:
                break
        return alt(*branches)

    def expansion(self) -> Node:
        items: list[Node] = []
        while True:
            if self.at_op("->"):
                self.i += 1
                self.take("NAME")  # an alias only names the tree node; the language is the same
                break
            if self.peek().kind == "NL" or self.at_op("|", ")", "]"):
                break
            items.append(self.expr())
        return seq(*items)

    def expr(self) -> Node:
        atom = self.atom()
        if self.at_op("?"):
            self.i += 1
            return opt(atom)
        if self.at_op("*"):
            self.i += 1
            return Rep(atom, 0, None)
        if self.at_op("+"):
            self.i += 1
            return Rep(atom, 1, None)
        if self.at_op("~"):
            self.i += 1
            low = int(self.take("NUMBER").text)
            high = low
            if self.at_op(".."):
                self.i += 1
                high = int(self.take("NUMBER").text)
            if high < low:
                raise ConstraintUnsupported(f"line {self.peek().line}: bad repetition range")
            return Rep(atom, low, high)
        return atom

    def atom(self) -> Node:
        tok = self.peek()
        if tok.kind == "OP" and tok.text in "([":
            self.i += 1
            self._skip_inner_newlines()
            inner = self.expansions_inner()
            close = ")" if tok.text == "(" else "]"
            self.take("OP", close)
            return inner if close == ")" else opt(inner)
        if tok.kind == "STRING":
            self.i += 1
            if self.at_op(".."):
                self.i += 1
                end = self.take("STRING")
                a, b = _string(tok), _string(end)
                if len(a) != 1 or len(b) != 1:
                    raise ConstraintUnsupported(f"line {tok.line}: ranges need single chars")
                return Cls(((a, b),))
            return Lit(_string(tok))
        if tok.kind == "REGEXP":
            self.i += 1
            return _regexp_class(tok)
        if tok.kind == "NAME":
            self.i += 1
            return Ref(_gbnf_name(tok.text))
        raise ConstraintUnsupported(f"line {tok.line}: unexpected {tok.text!r}")

    def _skip_inner_newlines(self) -> None:
        while self.peek().kind == "NL" and self.i < len(self.toks) - 1:
            self.i += 1

    def expansions_inner(self) -> Node:
        branches = [self.expansion_inner()]
        while self.at_op("|"):
            self.i += 1
            self._skip_inner_newlines()
            branches.append(self.expansion_inner())
        return alt(*branches)

    def expansion_inner(self) -> Node:
        items: list[Node] = []
        while True:
            self._skip_inner_newlines()
            if self.at_op("|", ")", "]"):
                break
            items.append(self.expr())
        return seq(*items)


def lark_to_grammar(text: str) -> Grammar:
    """Translate a lark grammar (with a ``start`` rule) into the grammar tree."""
    defs = _Parser(_tokens(text)).definitions()
    if "start" not in defs:
        raise ConstraintUnsupported("the lark grammar has no 'start' rule")
    grammar = Grammar()
    for name, (body, _line) in defs.items():
        grammar.rules[_gbnf_name(name)] = body
    known = set(grammar.rules)
    for name, (body, line) in defs.items():
        for ref in _refs(body):
            if ref not in known:
                raise ConstraintUnsupported(f"line {line}: {name} uses undefined {ref}")
    return grammar


def _refs(node: Node) -> set[str]:
    if isinstance(node, Ref):
        return {node.name}
    children = getattr(node, "items", None)
    if children is not None:
        return set().union(*(_refs(c) for c in children))
    if isinstance(node, Rep):
        return _refs(node.item)
    return set()


def lark_to_gbnf(text: str) -> str:
    """GBNF text of a lark grammar."""
    return lark_to_grammar(text).to_gbnf()
