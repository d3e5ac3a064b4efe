"""Rule parsing and rewriting for bracketed, context-free D0L-systems.

A module is one character; a rule maps one predecessor character to a
successor string. Rewriting applies every rule in parallel, ``iterations``
times, with :meth:`str.translate` so the work happens in C.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from .errors import SpecError

# Reserved for the parametric and context-sensitive syntax of ABOP.
_RESERVED = set("()<>:,*")


@dataclass(frozen=True)
class Rule:
    """One production ``predecessor -> successor``; ``index`` counts from 1, as users do."""

    predecessor: str
    successor: str
    index: int


def check_brackets(text: str, where: str) -> None:
    """Raise a :class:`SpecError` naming the position of the first unbalanced bracket."""
    stack: list[int] = []
    for pos, ch in enumerate(text):
        if ch == "[":
            stack.append(pos)
        elif ch == "]":
            if not stack:
                raise SpecError(f"{where}: ']' at position {pos + 1} closes no '['")
            stack.pop()
    if stack:
        raise SpecError(f"{where}: '[' at position {stack[-1] + 1} is never closed")


def parse_rules(texts: Sequence[str]) -> tuple[Rule, ...]:
    """Parse rule strings such as ``"F -> F[+F]F"``; rule ``k`` is named ``lsystem.rules[k]``."""
    rules: list[Rule] = []
    seen: dict[str, int] = {}
    for i, text in enumerate(texts, start=1):
        where = f"lsystem.rules[{i}] {text!r}"
        if text.count("->") != 1:
            raise SpecError(f"{where}: a rule is 'predecessor -> successor' with one '->'")
        arrow = text.index("->")
        left, right = text[:arrow].strip(), "".join(text[arrow + 2:].split())
        if not left:
            raise SpecError(f"{where}: no predecessor before '->' (position {arrow + 1})")
        bad = sorted(set(left + right) & _RESERVED)
        if bad:
            pos = min(text.find(b) for b in bad) + 1
            raise SpecError(f"{where}: '{text[pos - 1]}' at position {pos}: parametric, "
                            "conditional and context-sensitive rules are not supported yet; "
                            "use single-character modules")
        if len(left) != 1:
            raise SpecError(f"{where}: the predecessor '{left}' must be a single symbol")
        if left in "[]":
            raise SpecError(f"{where}: '{left}' cannot be rewritten")
        if left in seen:
            raise SpecError(f"{where}: a second rule for '{left}' (the first is "
                            f"lsystem.rules[{seen[left]}]); give one rule per symbol")
        check_brackets(right, where)
        seen[left] = i
        rules.append(Rule(left, right, i))
    return tuple(rules)


def rewrite(axiom: str, rules: Sequence[Rule], iterations: int) -> str:
    """Apply ``rules`` to ``axiom`` ``iterations`` times, all symbols in parallel.

    >>> from fabricate.lsystem import parse_rules
    >>> rewrite("F", parse_rules(["F -> F+F"]), 2)
    'F+F+F+F'
    """
    table = str.maketrans({r.predecessor: r.successor for r in rules})
    s = axiom
    for _ in range(iterations):
        s = s.translate(table)
    return s


def predict_counts(axiom: str, rules: Sequence[Rule], iterations: int) -> Counter[str]:
    """Exact count of each symbol after ``iterations`` rewrites, without building the string.

    Symbol counts evolve linearly (the growth matrix of a D0L-system), so the
    cost is ``iterations × symbols²`` whatever the string's length.
    """
    succ = {r.predecessor: Counter(r.successor) for r in rules}
    counts = Counter(axiom)
    for _ in range(iterations):
        nxt: Counter[str] = Counter()
        for sym, n in counts.items():
            if sym in succ:
                for s, k in succ[sym].items():
                    nxt[s] += n * k
            else:
                nxt[sym] += n
        counts = nxt
    return counts
