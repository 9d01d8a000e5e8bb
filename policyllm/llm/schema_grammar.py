"""Compile the JSON-schema subset our output models use into a grammar that always terminates.

Supported: objects (properties in declared order, required/optional, ``minProperties``,
``maxProperties``),
booleans, null, strings (``enum``, ``const``, ``minLength``/``maxLength``), numbers and integers
(``minimum``/``maximum``), arrays (``items``, ``minItems``/``maxItems``), ``enum``, ``const``,
``anyOf``/``oneOf`` and local ``$ref``. Output is compact JSON (no whitespace), keys in schema
order. Anything unbounded gets a default bound, so the grammar itself ends before any
reasonable ``max_tokens``; other keywords raise ConstraintUnsupported.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from .errors import ConstraintUnsupported
from .gbnf import (
    Grammar,
    Lit,
    Node,
    Ref,
    Rep,
    alt,
    bounded_string,
    decimal_range,
    int_range,
    opt,
    seq,
)

__all__ = ["schema_to_grammar", "schema_to_gbnf", "DEFAULT_MAX_STRING", "DEFAULT_MAX_ITEMS"]

DEFAULT_MAX_STRING = 128  # characters allowed in a string without maxLength
DEFAULT_MAX_ITEMS = 8  # items allowed in an array without maxItems
DEFAULT_NUMBER_BOUND = 1e6  # |x| bound of a number without minimum/maximum
NUMBER_DECIMALS = 2  # fraction digits a generated number may carry

_IGNORED = {"title", "description", "default", "examples", "$schema", "$id", "$defs",
            "definitions", "additionalProperties", "format"}


class _Compiler:
    def __init__(self, root_schema: Mapping[str, Any]) -> None:
        self.root_schema = root_schema
        self.grammar = Grammar()
        self.refs: dict[str, Ref] = {}

    def compile(self, schema: Mapping[str, Any], hint: str) -> Node:
        if not isinstance(schema, Mapping):
            raise ConstraintUnsupported(f"{hint}: a schema must be an object, got {schema!r}")
        if "$ref" in schema:
            return self._ref(str(schema["$ref"]))
        if "const" in schema:
            return Lit(_json(schema["const"]))
        if "enum" in schema:
            return alt(*(Lit(_json(v)) for v in schema["enum"]))
        for key in ("anyOf", "oneOf"):
            if key in schema:
                return alt(*(self.compile(s, hint) for s in schema[key]))
        kind = schema.get("type")
        if isinstance(kind, list):
            return alt(*(self.compile({**schema, "type": k}, hint) for k in kind))
        unknown = set(schema) - _IGNORED - _KNOWN.get(str(kind), set()) - {"type"}
        if unknown:
            raise ConstraintUnsupported(
                f"{hint}: schema keyword(s) {sorted(unknown)} are not supported by the compiler"
            )
        if kind == "object":
            return self._object(schema, hint)
        if kind == "boolean":
            return alt(Lit("true"), Lit("false"))
        if kind == "null":
            return Lit("null")
        if kind == "string":
            low = int(schema.get("minLength", 0))
            high = int(schema.get("maxLength", max(low, DEFAULT_MAX_STRING)))
            return self.grammar.add(f"{hint}-str", bounded_string(low, high))
        if kind in ("number", "integer"):
            return self.grammar.add(f"{hint}-num", self._number(schema, kind == "integer"))
        if kind == "array":
            return self._array(schema, hint)
        raise ConstraintUnsupported(f"{hint}: schema type {kind!r} is not supported")

    def _ref(self, ref: str) -> Node:
        if ref in self.refs:
            return self.refs[ref]
        prefix = next((p for p in ("#/$defs/", "#/definitions/") if ref.startswith(p)), None)
        if prefix is None:
            raise ConstraintUnsupported(f"only local $ref are supported, got {ref!r}")
        name = ref[len(prefix):]
        target = self.root_schema.get(prefix[2:-1], {}).get(name)
        if target is None:
            raise ConstraintUnsupported(f"$ref {ref!r} points nowhere")
        placeholder = self.grammar.add(name, Lit(f"<{ref}>"))
        self.refs[ref] = placeholder
        self.grammar.rules[placeholder.name] = self.compile(target, name)
        return placeholder

    def _number(self, schema: Mapping[str, Any], integer: bool) -> Node:
        low = schema.get("minimum", -DEFAULT_NUMBER_BOUND)
        high = schema.get("maximum", DEFAULT_NUMBER_BOUND)
        if "exclusiveMinimum" in schema or "exclusiveMaximum" in schema:
            raise ConstraintUnsupported("exclusive bounds are not supported; use minimum/maximum")
        if integer:
            lo, hi = int(-(-low // 1)), int(high // 1)
            if lo > hi:
                raise ConstraintUnsupported(f"integer range [{low}, {high}] is empty")
            branches: list[Node] = []
            if hi >= 0:
                branches.append(int_range(max(lo, 0), hi))
            if lo < 0:
                branches.append(seq(Lit("-"), int_range(max(-hi, 1), -lo)))
            return alt(*branches)
        try:
            return decimal_range(float(low), float(high), NUMBER_DECIMALS)
        except ValueError as exc:
            raise ConstraintUnsupported(str(exc)) from exc

    def _array(self, schema: Mapping[str, Any], hint: str) -> Node:
        item = self.compile(schema.get("items", {"type": "string"}), f"{hint}-item")
        low = int(schema.get("minItems", 0))
        high = int(schema.get("maxItems", max(low, DEFAULT_MAX_ITEMS)))
        if high == 0:
            return Lit("[]")
        more = Rep(seq(Lit(","), item), max(low - 1, 0), high - 1)
        body = seq(item, more)
        return seq(Lit("["), body if low >= 1 else opt(body), Lit("]"))

    def _object(self, schema: Mapping[str, Any], hint: str) -> Node:
        props: Mapping[str, Any] = schema.get("properties", {})
        if schema.get("additionalProperties", False) not in (False, None) and not props:
            raise ConstraintUnsupported(f"{hint}: free-form objects are not supported")
        required = set(schema.get("required", []))
        unknown = required - set(props)
        if unknown:
            raise ConstraintUnsupported(f"{hint}: required keys {sorted(unknown)} undeclared")
        names = list(props)
        if not names:
            return Lit("{}")
        min_props = int(schema.get("minProperties", 0))
        max_props = schema.get("maxProperties")
        if max_props is not None and int(max_props) < len(required):
            raise ConstraintUnsupported(f"{hint}: maxProperties is below the required keys")
        pairs = [
            seq(Lit(_json(name) + ":"), self.compile(props[name], f"{hint}-{name}"))
            for name in names
        ]
        n = len(names)
        # Keys come in schema order; each optional key may be skipped. With maxProperties the
        # rules also carry how many keys were written (count); without it count stays 0.
        counting = max_props is not None
        limit = int(max_props) if counting else n
        tails: dict[tuple[int, int], Node] = {}

        def tail(i: int, count: int) -> Node:
            """Keys i.. after ``count`` keys were written (each new key after a comma)."""
            if i == n or count >= limit:
                return Lit("")
            key = (i, count if counting else 0)
            if key not in tails:
                take = seq(Lit(","), pairs[i], tail(i + 1, count + 1))
                body = take if names[i] in required else alt(take, tail(i + 1, count))
                if tail(i + 1, count) == Lit("") and names[i] not in required:
                    body = opt(seq(Lit(","), pairs[i]))
                tails[key] = self._named(f"{hint}-tail{i}" + (f"-{count}" if counting else ""),
                                         body)
            return tails[key]

        # head_i: keys i.. when nothing was written yet (the first key has no comma)
        head: Node | None = None
        for i in range(n - 1, -1, -1):
            first = seq(pairs[i], tail(i + 1, 1))
            # a required key cannot be skipped; the last key is the only choice left
            head = first if names[i] in required or head is None else alt(first, head)
            head = self._named(f"{hint}-head{i}", head)
        assert head is not None
        if required or min_props >= 1:
            return seq(Lit("{"), head, Lit("}"))
        return seq(Lit("{"), opt(head), Lit("}"))

    def _named(self, hint: str, body: Node) -> Node:
        if body == Lit(""):
            return body
        return self.grammar.add(hint, body)


_KNOWN = {
    "object": {"properties", "required", "minProperties", "maxProperties"},
    "string": {"minLength", "maxLength"},
    "number": {"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"},
    "integer": {"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"},
    "array": {"items", "minItems", "maxItems"},
}


def _json(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), ensure_ascii=True)


def schema_to_grammar(schema: Mapping[str, Any]) -> Grammar:
    """The grammar of compact JSON documents valid under ``schema``."""
    compiler = _Compiler(schema)
    compiler.grammar.rules["root"] = compiler.compile(schema, "value")
    return compiler.grammar


def schema_to_gbnf(schema: Mapping[str, Any]) -> str:
    """GBNF text for llama.cpp's grammar sampler."""
    return schema_to_grammar(schema).to_gbnf()
