"""Arithmetic and logical expressions of parametric L-systems: our own parser and evaluator.

Nothing here reaches Python's ``eval``: text is tokenised, parsed by
precedence climbing into a small tree, and compiled into closures over a
tuple of parameter values. The only names are the rule's parameters, the
``[lsystem.define]`` constants (folded in at compile time) and the functions
in :data:`FUNCTIONS`; there is no attribute access, indexing or call of
anything else.

Operators, lowest precedence first: ``or ||``; ``and &&``; ``not !``;
``< <= > >= == !=``; ``+ -``; ``* /``; unary ``- +``; ``^ **`` (right
associative). Comparisons and logic give 1.0 or 0.0. Trigonometric functions
take and give degrees, as cpfg does.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence

from .errors import SpecError

Compiled = Callable[[Sequence[float]], float]


def _deg(f: Callable[[float], float]) -> Callable[[float], float]:
    return lambda x: f(math.radians(x))


def _inv_deg(f: Callable[..., float]) -> Callable[..., float]:
    return lambda *x: math.degrees(f(*x))


FUNCTIONS: dict[str, tuple[int, Callable[..., float]]] = {
    "sin": (1, _deg(math.sin)), "cos": (1, _deg(math.cos)), "tan": (1, _deg(math.tan)),
    "asin": (1, _inv_deg(math.asin)), "acos": (1, _inv_deg(math.acos)),
    "atan": (1, _inv_deg(math.atan)), "atan2": (2, _inv_deg(math.atan2)),
    "sqrt": (1, math.sqrt), "exp": (1, math.exp), "log": (1, math.log),
    "abs": (1, abs), "floor": (1, lambda x: float(math.floor(x))),
    "ceil": (1, lambda x: float(math.ceil(x))), "min": (-1, min), "max": (-1, max),
}

_TOKEN = re.compile(r"""
    (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<op>\*\*|<=|>=|==|!=|&&|\|\||[-+*/^<>!(),])
  | (?P<space>\s+)
""", re.VERBOSE)

_BINARY = {
    "or": (1, lambda a, b: 1.0 if (a != 0 or b != 0) else 0.0),
    "||": (1, lambda a, b: 1.0 if (a != 0 or b != 0) else 0.0),
    "and": (2, lambda a, b: 1.0 if (a != 0 and b != 0) else 0.0),
    "&&": (2, lambda a, b: 1.0 if (a != 0 and b != 0) else 0.0),
    "<": (4, lambda a, b: 1.0 if a < b else 0.0), "<=": (4, lambda a, b: 1.0 if a <= b else 0.0),
    ">": (4, lambda a, b: 1.0 if a > b else 0.0), ">=": (4, lambda a, b: 1.0 if a >= b else 0.0),
    "==": (4, lambda a, b: 1.0 if a == b else 0.0), "!=": (4, lambda a, b: 1.0 if a != b else 0.0),
    "+": (5, lambda a, b: a + b), "-": (5, lambda a, b: a - b),
    "*": (6, lambda a, b: a * b), "/": (6, lambda a, b: a / b),
    "^": (8, lambda a, b: a ** b), "**": (8, lambda a, b: a ** b),
}
_RIGHT_ASSOC = {"^", "**"}
_NOT_PREC, _UNARY_PREC = 3, 7


def _tokens(text: str, where: str) -> list[tuple[str, str, int]]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise SpecError(f"{where}: unexpected '{text[pos]}' at position {pos + 1} of "
                            f"expression {text!r}")
        kind = m.lastgroup
        if kind != "space":
            val = m.group()
            if kind == "name" and val in ("and", "or", "not"):
                kind = "op"
            out.append((kind, val, pos))
        pos = m.end()
    out.append(("end", "", len(text)))
    return out


class _Parser:
    def __init__(self, text: str, names: Mapping[str, int], constants: Mapping[str, float],
                 where: str) -> None:
        self.text, self.names, self.constants, self.where = text, names, constants, where
        self.toks = _tokens(text, where)
        self.i = 0

    def error(self, msg: str, pos: int | None = None) -> SpecError:
        p = self.toks[self.i][2] if pos is None else pos
        return SpecError(f"{self.where}: {msg} at position {p + 1} of expression {self.text!r}")

    def peek(self) -> tuple[str, str, int]:
        return self.toks[self.i]

    def take(self) -> tuple[str, str, int]:
        t = self.toks[self.i]
        if t[0] != "end":
            self.i += 1
        return t

    def expect(self, val: str) -> None:
        kind, v, pos = self.take()
        if v != val or kind != "op":
            raise self.error(f"expected '{val}', found '{v or 'end'}'", pos)

    def parse(self) -> Compiled | float:
        node = self.expression(0)
        kind, v, pos = self.peek()
        if kind != "end":
            raise self.error(f"unexpected '{v}'", pos)
        return node

    def expression(self, min_prec: int) -> Compiled | float:
        left = self.unary()
        while True:
            kind, op, pos = self.peek()
            if kind != "op" or op not in _BINARY:
                return left
            prec, fn = _BINARY[op]
            if prec < min_prec:
                return left
            self.take()
            right = self.expression(prec if op in _RIGHT_ASSOC else prec + 1)
            left = _combine(fn, left, right)

    def unary(self) -> Compiled | float:
        kind, op, pos = self.peek()
        if kind == "op" and op in ("-", "+"):
            self.take()
            operand = self.expression(_UNARY_PREC)
            return operand if op == "+" else _combine1(lambda a: -a, operand)
        if kind == "op" and op in ("not", "!"):
            self.take()
            operand = self.expression(_NOT_PREC)
            return _combine1(lambda a: 1.0 if a == 0 else 0.0, operand)
        return self.primary()

    def primary(self) -> Compiled | float:
        if self.peek()[0] == "end":
            raise self.error("expression ends too early")
        kind, val, pos = self.take()
        if kind == "num":
            return float(val)
        if kind == "op" and val == "(":
            node = self.expression(0)
            self.expect(")")
            return node
        if kind == "name":
            nxt = self.peek()
            if nxt[0] == "op" and nxt[1] == "(":
                return self.call(val, pos)
            if val in self.names:
                idx = self.names[val]
                return lambda v, idx=idx: v[idx]
            if val in self.constants:
                return float(self.constants[val])
            if val in FUNCTIONS:
                raise self.error(f"function '{val}' needs arguments in parentheses", pos)
            known = sorted(self.names) + sorted(self.constants)
            raise self.error(f"unknown name '{val}' (known: {', '.join(known) or 'none'}; "
                             "define constants in [lsystem.define])", pos)
        raise self.error(f"unexpected '{val}'", pos)

    def call(self, name: str, pos: int) -> Compiled | float:
        if name not in FUNCTIONS:
            raise self.error(f"unknown function '{name}' (known: {', '.join(sorted(FUNCTIONS))})",
                             pos)
        arity, fn = FUNCTIONS[name]
        self.expect("(")
        args: list[Compiled | float] = []
        if not (self.peek()[0] == "op" and self.peek()[1] == ")"):
            args.append(self.expression(0))
            while self.peek()[0] == "op" and self.peek()[1] == ",":
                self.take()
                args.append(self.expression(0))
        self.expect(")")
        if (arity >= 0 and len(args) != arity) or (arity < 0 and not args):
            want = f"{arity}" if arity >= 0 else "at least 1"
            raise self.error(f"{name}() takes {want} argument(s), got {len(args)}", pos)
        if all(isinstance(a, float) for a in args):
            return _safe_const(fn, args, self, pos)
        parts = [a if callable(a) else (lambda v, c=a: c) for a in args]
        if len(parts) == 1:
            p0 = parts[0]
            return lambda v: float(fn(p0(v)))
        return lambda v: float(fn(*[p(v) for p in parts]))


def _safe_const(fn: Callable[..., float], args: list, parser: _Parser, pos: int) -> float:
    try:
        return float(fn(*args))
    except (ValueError, ZeroDivisionError, OverflowError) as exc:
        raise parser.error(f"math error ({exc})", pos) from None


def _combine(fn: Callable[[float, float], float], a: Compiled | float,
             b: Compiled | float) -> Compiled | float:
    if not callable(a) and not callable(b):
        try:
            return float(fn(a, b))
        except (ZeroDivisionError, OverflowError, ValueError, TypeError):
            pass  # leave it for run time, where the error names the rule and module
    fa = a if callable(a) else (lambda v, c=a: c)
    fb = b if callable(b) else (lambda v, c=b: c)
    return lambda v: fn(fa(v), fb(v))


def _combine1(fn: Callable[[float], float], a: Compiled | float) -> Compiled | float:
    if not callable(a):
        return float(fn(a))
    return lambda v: fn(a(v))


def compile_expr(text: str, names: Sequence[str], constants: Mapping[str, float],
                 where: str) -> Compiled:
    """Compile ``text`` to a function of the parameter values (in the order of ``names``).

    Raises :class:`SpecError` naming ``where`` and the position for any syntax
    error or unknown name.
    """
    if not text.strip():
        raise SpecError(f"{where}: empty expression")
    node = _Parser(text, {n: i for i, n in enumerate(names)}, constants, where).parse()
    if callable(node):
        return node
    c = float(node)
    return lambda v: c


def constant(text: str, constants: Mapping[str, float], where: str) -> float:
    """Evaluate an expression with no parameters (axiom arguments, defines)."""
    try:
        return float(compile_expr(text, (), constants, where)(()))
    except (ZeroDivisionError, ValueError, OverflowError, TypeError) as exc:
        raise SpecError(f"{where}: math error in {text!r} ({exc})") from None
