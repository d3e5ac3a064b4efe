"""L-systems of ABOP (ch. 1-2): parsing rules and rewriting.

Rule syntax (ABOP notation)::

    [left <] pred [> right] [: condition] -> successor [: probability]

Modules are one character, optionally with arguments: ``A(x*2, y)``. A module
string is either a ``str`` (no module has arguments) or a list of
``(symbol, args)`` tuples with ``args`` a tuple of floats.

Two rewriting paths give the same result where both apply: bracketed D0L
systems (no parameters, context, conditions or probabilities) are rewritten
with :meth:`str.translate` in C; everything else goes through the general
rewriter, which matches contexts ABOP's way (skipping branches, and the start
of the enclosing branch for left contexts, and the ``ignore`` symbols).
"""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

from .errors import SpecError
from .expr import Compiled, compile_expr, constant

Module = tuple[str, tuple[float, ...]]
Modules = str | list[Module]

# Characters with a role in the rule syntax: never module symbols.
_SYNTAX = set("()<>:,")


@dataclass(frozen=True)
class Template:
    """One module of a successor: its symbol and compiled argument expressions."""

    symbol: str
    args: tuple[Compiled, ...]


@dataclass(frozen=True)
class Pattern:
    """One module of a predecessor or context: its symbol and formal parameter names."""

    symbol: str
    params: tuple[str, ...]


@dataclass(frozen=True)
class Rule:
    """A parsed production; ``index`` counts from 1, as users do."""

    index: int
    text: str
    predecessor: Pattern
    left: tuple[Pattern, ...]
    right: tuple[Pattern, ...]
    condition: Compiled | None
    condition_text: str
    successor: tuple[Template, ...]
    successor_text: str
    probability: float | None

    @property
    def where(self) -> str:
        return f"lsystem.rules[{self.index}] {self.text!r}"

    @property
    def head(self) -> tuple:
        """What must match for rules to be alternatives of one stochastic choice:
        predecessor and arity, contexts, condition (``*`` is no condition)."""
        cond = "".join(self.condition_text.split())
        return (self.predecessor.symbol, len(self.predecessor.params),
                tuple(p.symbol for p in self.left), tuple(p.symbol for p in self.right),
                "" if cond == "*" else cond)

    @property
    def plain(self) -> bool:
        """True for a D0L production: no parameters, context, condition or probability."""
        return (not self.predecessor.params and not self.left and not self.right
                and self.condition is None and self.probability is None
                and all(not t.args for t in self.successor))


@dataclass(frozen=True)
class Grammar:
    """All rules of a spec, grouped for rewriting."""

    rules: tuple[Rule, ...]
    ignore: frozenset[str]

    @property
    def plain(self) -> bool:
        return all(r.plain for r in self.rules)

    @property
    def context_free(self) -> bool:
        return all(not r.left and not r.right for r in self.rules)


# --------------------------------------------------------------------------- parsing

def check_brackets(text: str, where: str, offset: int = 0) -> None:
    """Raise a :class:`SpecError` naming the position (after ``offset``) of an unbalanced bracket."""
    stack: list[int] = []
    depth = 0  # parentheses: brackets inside arguments do not count
    for pos, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif depth == 0 and ch == "[":
            stack.append(pos)
        elif depth == 0 and ch == "]":
            if not stack:
                raise SpecError(f"{where}: ']' at position {offset + pos + 1} closes no '['")
            stack.pop()
    if stack:
        raise SpecError(f"{where}: '[' at position {offset + stack[-1] + 1} is never closed")


def _split_top(text: str, sep: str) -> list[tuple[str, int]]:
    """Split at ``sep`` outside parentheses; returns (part, offset) pairs."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append((text[start:i], start))
            start = i + 1
    parts.append((text[start:], start))
    return parts


def _modules_text(text: str, offset: int, where: str) -> list[tuple[str, list[tuple[str, int]], int]]:
    """Split a module string into (symbol, [(arg text, offset)], position) triples."""
    out = []
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch.isspace():
            i += 1
            continue
        if ch in _SYNTAX:
            raise SpecError(f"{where}: unexpected '{ch}' at position {offset + i + 1}")
        pos = offset + i
        i += 1
        while i < n and text[i].isspace():
            i += 1
        args: list[tuple[str, int]] = []
        if i < n and text[i] == "(":
            depth, j = 0, i
            while j < n:
                if text[j] == "(":
                    depth += 1
                elif text[j] == ")":
                    depth -= 1
                    if depth == 0:
                        break
                j += 1
            if j >= n:
                raise SpecError(f"{where}: '(' at position {offset + i + 1} is never closed")
            inner = text[i + 1:j]
            if not inner.strip():
                raise SpecError(f"{where}: empty argument list at position {offset + i + 1}")
            args = [(a, offset + i + 1 + o) for a, o in _split_top(inner, ",")]
            i = j + 1
        out.append((ch, args, pos))
    return out


def _patterns(text: str, offset: int, where: str) -> tuple[Pattern, ...]:
    pats = []
    for sym, args, pos in _modules_text(text, offset, where):
        names = []
        for a, apos in args:
            name = a.strip()
            if not name.isidentifier():
                raise SpecError(f"{where}: '{name}' at position {apos + 1} is not a parameter "
                                "name (a predecessor lists names, such as A(x, y))")
            if name in names:
                raise SpecError(f"{where}: parameter '{name}' appears twice in {sym}(...)")
            names.append(name)
        pats.append(Pattern(sym, tuple(names)))
    return tuple(pats)


def parse_rule(text: str, index: int, constants: Mapping[str, float]) -> Rule:
    """Parse one production (``index`` from 1) against the ``define`` constants."""
    where = f"lsystem.rules[{index}] {text!r}"
    arrows = [i for i in range(len(text) - 1) if text[i:i + 2] == "->"]
    if len(arrows) != 1:
        raise SpecError(f"{where}: a rule is 'predecessor -> successor' with exactly one '->'")
    arrow = arrows[0]
    head, tail = text[:arrow], text[arrow + 2:]

    # head: [left <] pred [> right] [: condition]
    head_parts = _split_top(head, ":")
    if len(head_parts) > 2:
        raise SpecError(f"{where}: more than one ':' before '->' "
                        f"(position {head_parts[2][1]})")
    ctx_text = head_parts[0][0]
    cond_text = head_parts[1][0].strip() if len(head_parts) == 2 else ""
    left_text, pred_off = "", 0
    lp = _split_top(ctx_text, "<")
    if len(lp) > 2:
        raise SpecError(f"{where}: more than one '<' (position {lp[2][1]})")
    if len(lp) == 2:
        left_text, (ctx_text, pred_off) = lp[0][0], lp[1]
    rp = _split_top(ctx_text, ">")
    if len(rp) > 2:
        raise SpecError(f"{where}: more than one '>' before '->' (position {pred_off + rp[2][1]})")
    pred_text, right_text = rp[0][0], (rp[1][0] if len(rp) == 2 else "")
    right_off = pred_off + (rp[1][1] if len(rp) == 2 else 0)

    pred = _patterns(pred_text, pred_off, where)
    if len(pred) != 1:
        what = "no predecessor" if not pred else f"the predecessor '{pred_text.strip()}'"
        raise SpecError(f"{where}: {what}: a predecessor is one module, such as F or A(x, y)")
    predecessor = pred[0]
    if predecessor.symbol in "[]":
        raise SpecError(f"{where}: '{predecessor.symbol}' cannot be rewritten")
    left = _patterns(left_text, 0, where)
    right = _patterns(right_text, right_off, where)
    for p in left + right:
        if p.symbol in "[]":
            raise SpecError(f"{where}: brackets in a context are not supported; contexts "
                            "already skip over branches")
    names = list(predecessor.params)
    for p in left + right:
        for nm in p.params:
            if nm in names:
                raise SpecError(f"{where}: parameter '{nm}' is used twice")
            names.append(nm)

    condition = None
    if cond_text and cond_text != "*":
        condition = compile_expr(cond_text, names, constants, f"{where} condition")

    # tail: successor [: probability]
    tail_parts = _split_top(tail, ":")
    if len(tail_parts) > 2:
        raise SpecError(f"{where}: more than one ':' after '->'")
    succ_text = tail_parts[0][0]
    probability = None
    if len(tail_parts) == 2:
        probability = constant(tail_parts[1][0], constants, f"{where} probability")
        if not 0.0 <= probability <= 1.0:
            raise SpecError(f"{where}: probability {probability:g} is not between 0 and 1")
    succ_off = arrow + 2
    check_brackets(succ_text, where, succ_off)
    successor = []
    for sym, args, pos in _modules_text(succ_text, succ_off, where):
        fns = tuple(compile_expr(a, names, constants, f"{where} argument of {sym}")
                    for a, _ in args)
        successor.append(Template(sym, fns))
    return Rule(index, text, predecessor, left, right, condition, cond_text,
                tuple(successor), "".join(succ_text.split()), probability)


def parse_grammar(texts: Sequence[str], constants: Mapping[str, float],
                  ignore: str = "") -> Grammar:
    """Parse and cross-check all rules: stochastic groups must sum to 1."""
    rules = tuple(parse_rule(t, i, constants) for i, t in enumerate(texts, start=1))
    groups: dict[tuple, list[Rule]] = {}
    for r in rules:
        groups.setdefault(r.head, []).append(r)
    for key, group in groups.items():
        if len(group) == 1 and group[0].probability is None:
            continue
        missing = [r for r in group if r.probability is None]
        if missing:
            first = group[0] if group[0] is not missing[0] else group[1]
            raise SpecError(
                f"{missing[0].where}: {len(group)} rules for '{key[0]}' with the same context "
                f"and condition (also lsystem.rules[{first.index}]); give each a probability "
                "(': 0.5' after the successor) or a condition")
        total = sum(r.probability for r in group)  # type: ignore[misc]
        if abs(total - 1.0) > 1e-9:
            idx = ", ".join(str(r.index) for r in group)
            raise SpecError(f"lsystem.rules[{idx}]: the probabilities for '{key[0]}' sum to "
                            f"{total:.12g}, not 1")
    return Grammar(rules, frozenset(ignore))


def parse_axiom(text: str, constants: Mapping[str, float]) -> Modules:
    """The axiom as a module string; arguments are constant expressions."""
    where = "lsystem.axiom"
    check_brackets(text, where)
    mods = _modules_text(text, 0, where)
    if all(not a for _, a, _ in mods):
        return "".join(s for s, _, _ in mods)
    return [(s, tuple(constant(a, constants, f"{where} argument of {s}") for a, _ in args))
            for s, args, _ in mods]


# --------------------------------------------------------------------------- rewriting

class GrowthLimit(SpecError):
    """Rewriting would exceed the module limit; ``safe`` is the largest safe iteration count."""

    def __init__(self, message: str, safe: int) -> None:
        super().__init__(message)
        self.safe = safe


def rewrite(axiom: Modules, grammar: Grammar, iterations: int, seed: int = 0,
            max_modules: int | None = None) -> Modules:
    """Apply the grammar ``iterations`` times to ``axiom``, all modules in parallel.

    Raises :class:`GrowthLimit` before (D0L: predicted exactly) or while
    (otherwise: as soon as a step exceeds it) the string grows past ``max_modules``.
    """
    if grammar.plain and isinstance(axiom, str) and max_modules is not None:
        _guard_plain(axiom, grammar, iterations, max_modules)
    gen = derivations(axiom, grammar, seed, max_modules, iterations)
    mods = next(gen)
    for _ in range(iterations):
        mods = next(gen)
    return mods


def derivations(axiom: Modules, grammar: Grammar, seed: int = 0,
                max_modules: int | None = None, planned: int | None = None) -> Iterator[Modules]:
    """The axiom, then each derivation step after another (one random stream for all)."""
    if grammar.plain and isinstance(axiom, str):
        table = str.maketrans({r.predecessor.symbol: r.successor_text for r in grammar.rules})
        succ = _successor_counts(grammar)
        counts = Counter(axiom)  # kept by the growth matrix: no pass over the string
        s = axiom
        yield s
        step = 0
        while True:
            step += 1
            if max_modules is not None:
                counts = _grow(counts, succ)
                if sum(counts.values()) > max_modules:
                    _guard_plain(s, grammar, 1, max_modules, step - 1, planned)  # raises
            s = s.translate(table)
            yield s
    mods: list[Module] = [(c, ()) for c in axiom] if isinstance(axiom, str) else list(axiom)
    yield mods
    by_symbol = _by_symbol(grammar)
    rng = random.Random(seed)
    step = 0
    while True:
        step += 1
        mods = _step(mods, grammar, by_symbol, rng, step, max_modules, planned)
        yield mods


def predict_counts(axiom: str, grammar: Grammar, iterations: int) -> Counter[str]:
    """Exact symbol counts of a D0L system after ``iterations`` rewrites, without the string.

    Counts evolve linearly (the growth matrix), so the cost does not depend on
    the string's length.
    """
    succ = _successor_counts(grammar)
    counts = Counter(axiom)
    for _ in range(iterations):
        counts = _grow(counts, succ)
    return counts


def _successor_counts(grammar: Grammar) -> dict[str, Counter[str]]:
    return {r.predecessor.symbol: Counter(r.successor_text) for r in grammar.rules}


def _grow(counts: Counter[str], succ: dict[str, Counter[str]]) -> Counter[str]:
    """Symbol counts one D0L step later."""
    nxt: Counter[str] = Counter()
    for sym, n in counts.items():
        for s, k in (succ[sym].items() if sym in succ else ((sym, 1),)):
            nxt[s] += n * k
    return nxt


def _guard_plain(axiom: str, grammar: Grammar, iterations: int, limit: int, done: int = 0,
                 planned: int | None = None) -> None:
    """Refuse, before rewriting, ``iterations`` more steps from ``axiom`` (``done`` already)."""
    succ = _successor_counts(grammar)
    counts = Counter(axiom)
    for n in range(1, iterations + 1):
        counts = _grow(counts, succ)
        if sum(counts.values()) > limit:
            total = planned if planned is not None else done + iterations
            predicted = sum(predict_counts(axiom, grammar, total - done).values())
            raise GrowthLimit(
                f"lsystem.iterations: {total} iterations would derive {predicted:,} modules, "
                f"more than the limit of {limit:,}; use at most {done + n - 1} iterations",
                done + n - 1)


def _brackets(mods: list[Module]) -> list[int]:
    match = [-1] * len(mods)
    stack = []
    for i, (s, _) in enumerate(mods):
        if s == "[":
            stack.append(i)
        elif s == "]" and stack:
            j = stack.pop()
            match[i], match[j] = j, i
    return match


def _left(mods: list[Module], match: list[int], i: int, pats: tuple[Pattern, ...],
          ignore: frozenset[str]) -> tuple[float, ...] | None:
    j = i - 1
    found: list[tuple[float, ...]] = []
    for p in reversed(pats):
        while j >= 0:
            s = mods[j][0]
            if s == "]" and match[j] >= 0:
                j = match[j] - 1  # a complete branch before us is not our ancestor
            elif s == "[" or s in ignore:
                j -= 1  # the start of our own branch: the parent continues before it
            else:
                break
        if j < 0 or mods[j][0] != p.symbol or len(mods[j][1]) != len(p.params):
            return None
        found.append(mods[j][1])
        j -= 1
    out: tuple[float, ...] = ()
    for args in reversed(found):
        out += args
    return out


def _right(mods: list[Module], match: list[int], i: int, pats: tuple[Pattern, ...],
           ignore: frozenset[str]) -> tuple[float, ...] | None:
    j, n = i + 1, len(mods)
    out: tuple[float, ...] = ()
    for p in pats:
        while j < n:
            s = mods[j][0]
            if s == "[" and match[j] >= 0:
                j = match[j] + 1  # skip a side branch
            elif s in ignore:
                j += 1
            else:
                break
        if j >= n or mods[j][0] != p.symbol or len(mods[j][1]) != len(p.params):
            return None
        out += mods[j][1]
        j += 1
    return out


def _by_symbol(grammar: Grammar) -> dict[str, list[list[Rule]]]:
    """Rules per predecessor symbol, in order; a stochastic group is one entry."""
    by_symbol: dict[str, list[list[Rule]]] = {}
    for r in grammar.rules:
        groups = by_symbol.setdefault(r.predecessor.symbol, [])
        if (r.probability is not None and groups and groups[-1][0].probability is not None
                and groups[-1][0].head == r.head):
            groups[-1].append(r)
        else:
            groups.append([r])
    return by_symbol


def _step(mods: list[Module], grammar: Grammar, by_symbol: dict[str, list[list[Rule]]],
          rng: random.Random, step: int, max_modules: int | None,
          planned: int | None) -> list[Module]:
    """One parallel derivation step of the general rewriter."""
    match = _brackets(mods) if not grammar.context_free else []
    ignore = grammar.ignore
    limit = max_modules if max_modules is not None else math.inf
    out: list[Module] = []
    for i, mod in enumerate(mods):
        groups = by_symbol.get(mod[0])
        if groups is None:
            out.append(mod)
            continue
        args = mod[1]
        for group in groups:
            r = group[0]
            if len(args) != len(r.predecessor.params):
                continue
            vals = args
            if r.left:
                lv = _left(mods, match, i, r.left, ignore)
                if lv is None:
                    continue
                vals = vals + lv
            if r.right:
                rv = _right(mods, match, i, r.right, ignore)
                if rv is None:
                    continue
                vals = vals + rv
            try:
                if r.condition is not None and r.condition(vals) == 0:
                    continue
                if len(group) > 1 or r.probability is not None:
                    r = _choose(group, rng)
                for t in r.successor:
                    out.append((t.symbol, tuple([f(vals) for f in t.args])) if t.args
                               else (t.symbol, ()))
            except (ZeroDivisionError, ValueError, OverflowError, TypeError) as exc:
                raise SpecError(f"{r.where}: math error rewriting module "
                                f"{format_module(mod)} at iteration {step} ({exc})") from None
            break
        else:
            out.append(mod)
        if len(out) > limit:
            total = f"{planned} iterations" if planned is not None else f"iteration {step}"
            raise GrowthLimit(
                f"lsystem.iterations: {total} would derive more than the limit of "
                f"{max_modules:,} modules (iteration {step} alone does); use at most "
                f"{step - 1} iterations", step - 1)
    for sym, args in out:
        for a in args:
            if not math.isfinite(a):
                raise SpecError(f"lsystem: module {format_module((sym, args))} has a non-finite "
                                f"argument at iteration {step}; check the rules' expressions")
    return out


def _choose(group: list[Rule], rng: random.Random) -> Rule:
    x = rng.random()
    acc = 0.0
    for r in group:
        acc += r.probability or 0.0
        if x < acc:
            return r
    return group[-1]


def format_module(mod: Module) -> str:
    sym, args = mod
    if not args:
        return sym
    return sym + "(" + ",".join(f"{a:g}" for a in args) + ")"


def to_text(mods: Modules) -> str:
    """The module string as text, e.g. ``B(1)A(8,7)``."""
    if isinstance(mods, str):
        return mods
    return "".join(format_module(m) for m in mods)
