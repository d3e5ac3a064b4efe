"""Rewriting and turtle speed, in modules per second (not part of the test suite).

    python3 bench/rewrite.py

Measures (1) a parametric system deriving over a million modules (ABOP 2.6's
monopodial tree rules, general rewriter), (2) the D0L seed flower (str.translate
path), (3) the turtle over both strings. Best of three runs each.
"""

from __future__ import annotations

import time

from fabricate import lsystem, spec, turtle

PARAMETRIC = """
[lsystem]
axiom = "A(1,10)"
iterations = 18
rules = [
  "A(l,w) -> !(w)F(l)[&(45)B(l*0.6,w*0.707)]/(137.5)A(l*0.9,w*0.707)",
  "B(l,w) -> !(w)F(l)[-(45)$C(l*0.6,w*0.707)]C(l*0.9,w*0.707)",
  "C(l,w) -> !(w)F(l)[+(45)$B(l*0.6,w*0.707)]B(l*0.9,w*0.707)",
]
"""
D0L = """
[lsystem]
axiom = "F"
iterations = 9
angle = 30
rules = ["F -> F[+F]F[-F]F"]
"""


def best(fn, runs=3):
    times = []
    out = None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    for label, text in (("parametric (ABOP 2.6 rules, n = 18)", PARAMETRIC),
                        ("D0L seed flower (n = 9)", D0L)):
        s = spec.loads(text)
        ls = s.lsystem
        t, mods = best(lambda: lsystem.rewrite(ls.axiom, ls.grammar, ls.iterations, ls.seed))
        print(f"{label}: {len(mods):,} modules derived in {t:.2f} s "
              f"({len(mods) / t / 1e6:.2f} M modules/s)")
        tt, (seg, _) = best(lambda: turtle.interpret(mods, s.turtle, ls.angle, ls.iterations))
        print(f"  turtle: {len(mods):,} modules, {len(seg):,} segments in {tt:.2f} s "
              f"({len(mods) / tt / 1e6:.2f} M modules/s)")


if __name__ == "__main__":
    main()
