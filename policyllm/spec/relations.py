"""Linear relations between parameters, written as text: ``v_min + 0.5 <= v_max``.

The text is a spec written by an engineer (never model output); it is parsed with Python's
``ast`` into ``sum(coeffs[name] * name) <= bound`` and anything non-linear is refused.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field

__all__ = ["LinearRelation", "parse_relation", "RelationSyntaxError", "MAX_RELATION_CHARS"]

MAX_RELATION_CHARS = 500  # longer relation texts are refused (they are written by hand)


class RelationSyntaxError(ValueError):
    """The relation text is not a linear inequality over parameter names."""


@dataclass(frozen=True)
class LinearRelation:
    """``sum(coeffs[p] * p) <= bound`` (``==`` relations are two of these)."""

    text: str
    coeffs: dict[str, float] = field(default_factory=dict)
    bound: float = 0.0

    def slack(self, values: dict[str, float]) -> float:
        """bound - lhs: >= 0 when the relation holds."""
        lhs = sum(c * float(values[name]) for name, c in self.coeffs.items())
        return self.bound - lhs

    def holds(self, values: dict[str, float], tol: float = 1e-9) -> bool:
        return self.slack(values) >= -tol


Linear = tuple[dict[str, float], float]  # (coefficients, constant)


def _scale(expr: Linear, k: float) -> Linear:
    return {n: c * k for n, c in expr[0].items()}, expr[1] * k


def _add(a: Linear, b: Linear) -> Linear:
    coeffs = dict(a[0])
    for name, c in b[0].items():
        coeffs[name] = coeffs.get(name, 0.0) + c
    return coeffs, a[1] + b[1]


def _linear(node: ast.AST, text: str) -> Linear:
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(
        node.value, bool
    ):
        try:
            number = float(node.value)
        except OverflowError:
            raise RelationSyntaxError(f"{text!r} holds a number too large for a float") from None
        return {}, number
    if isinstance(node, ast.Name):
        return {node.id: 1.0}, 0.0
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        inner = _linear(node.operand, text)
        return _scale(inner, -1.0 if isinstance(node.op, ast.USub) else 1.0)
    if isinstance(node, ast.BinOp):
        left, right = _linear(node.left, text), _linear(node.right, text)
        if isinstance(node.op, ast.Add):
            return _add(left, right)
        if isinstance(node.op, ast.Sub):
            return _add(left, _scale(right, -1.0))
        if isinstance(node.op, ast.Mult):
            if not left[0]:
                return _scale(right, left[1])
            if not right[0]:
                return _scale(left, right[1])
            raise RelationSyntaxError(f"{text!r} multiplies two parameters; only linear relations are allowed")
        if isinstance(node.op, ast.Div):
            if right[0] or right[1] == 0.0:
                raise RelationSyntaxError(f"{text!r} divides by a parameter or by zero")
            return _scale(left, 1.0 / right[1])
    raise RelationSyntaxError(
        f"{text!r} is not a linear expression of parameter names and numbers"
    )


def parse_relation(text: str) -> list[LinearRelation]:
    """Parse ``lhs OP rhs`` (OP one of <=, >=, ==) into one or two ``<=`` relations."""
    if len(text) > MAX_RELATION_CHARS:
        raise RelationSyntaxError(
            f"{text[:40]!r}... is {len(text)} characters long (at most {MAX_RELATION_CHARS})"
        )
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except (SyntaxError, ValueError, RecursionError, MemoryError):  # ValueError: NUL byte
        raise RelationSyntaxError(f"{text!r} is not a valid expression") from None
    if not isinstance(tree, ast.Compare) or len(tree.ops) != 1:
        raise RelationSyntaxError(f"{text!r} must be one comparison: a <= b, a >= b or a == b")
    op = tree.ops[0]
    try:
        left, right = _linear(tree.left, text), _linear(tree.comparators[0], text)
    except RecursionError:
        raise RelationSyntaxError(f"{text!r} is nested too deeply") from None
    diff = _add(left, _scale(right, -1.0))  # left - right
    coeffs = {n: c for n, c in diff[0].items() if c != 0.0}
    if not coeffs:
        raise RelationSyntaxError(f"{text!r} names no parameter")
    if not all(math.isfinite(c) for c in (*coeffs.values(), diff[1])):
        raise RelationSyntaxError(f"{text!r} has a coefficient or bound that is not finite")
    le = LinearRelation(text, coeffs, -diff[1])  # left - right <= 0
    ge = LinearRelation(text, {n: -c for n, c in coeffs.items()}, diff[1])
    if isinstance(op, ast.LtE | ast.Lt):
        return [le]
    if isinstance(op, ast.GtE | ast.Gt):
        return [ge]
    if isinstance(op, ast.Eq):
        return [le, ge]
    raise RelationSyntaxError(f"{text!r}: use <=, >= or ==")
