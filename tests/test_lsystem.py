import pytest

from fabricate.errors import SpecError
from fabricate.lsystem import parse_grammar, predict_counts, rewrite


def parse_rules(texts):
    return parse_grammar(texts, {})

PAPER = parse_rules(["F -> F[+F]F[-F]F"])


def test_paper_rule_exact_strings():
    assert rewrite("F", PAPER, 0) == "F"
    assert rewrite("F", PAPER, 1) == "F[+F]F[-F]F"
    assert rewrite("F", PAPER, 2) == (
        "F[+F]F[-F]F[+F[+F]F[-F]F]F[+F]F[-F]F[-F[+F]F[-F]F]F[+F]F[-F]F")


def test_several_predecessors_rewrite_in_parallel():
    # Lindenmayer's algae (ABOP 1.1): A -> AB, B -> A.
    rules = parse_rules(["A -> AB", "B -> A"])
    assert [rewrite("A", rules, n) for n in range(5)] == ["A", "AB", "ABA", "ABAAB", "ABAABABA"]


def test_whitespace_in_successor_is_ignored():
    assert rewrite("F", parse_rules(["F -> F [ + F ] F"]), 1) == "F[+F]F"


def test_predicted_counts_are_exact():
    for n in range(6):
        s = rewrite("F", PAPER, n)
        counts = predict_counts("F", PAPER, n)
        assert sum(counts.values()) == len(s)
        assert counts["F"] == s.count("F") == 5 ** n


@pytest.mark.parametrize("rule, match", [
    ("F = FF", r"lsystem\.rules\[1\] 'F = FF': a rule is 'predecessor -> successor'"),
    (" -> FF", r"no predecessor: a predecessor is one module"),
    ("FG -> F", r"the predecessor 'FG': a predecessor is one module"),
    ("F -> F[+F", r"'\[' at position 7 is never closed"),
    ("F -> F]+F", r"'\]' at position 7 closes no '\['"),
    ("A(x+1) -> A(x)", r"'x\+1' at position 3 is not a parameter name"),
    ("A(x) -> A(x+)", r"argument of A: expression ends too early at position 3 of expression 'x\+'"),
    ("A(x) -> A(y)", r"unknown name 'y' \(known: x"),
    ("F -> F(", r"'\(' at position 7 is never closed"),
    ("[ -> F", r"'\[' cannot be rewritten"),
])
def test_bad_rules_name_rule_and_position(rule, match):
    with pytest.raises(SpecError, match=match):
        parse_rules([rule])


def test_duplicate_predecessor_names_both_rules():
    with pytest.raises(SpecError, match=r"rules\[1\].*2 rules for 'F' with the same context and "
                       r"condition \(also lsystem\.rules\[2\]\); give each a probability"):
        parse_rules(["F -> FF", "F -> F+F"])


from fabricate.lsystem import derivations, parse_axiom, to_text  # noqa: E402


def test_abop_1_10_1_parametric_derivation():
    # ABOP section 1.10.1, with the strings the book gives for each step.
    g = parse_grammar(["A(x,y) : y <= 3 -> A(x*2, x+y)", "A(x,y) : y > 3 -> B(x)A(x/y, 0)",
                       "B(x) : x < 1 -> C", "B(x) : x >= 1 -> B(x-1)"], {})
    ax = parse_axiom("B(2)A(4,4)", {})
    assert [to_text(rewrite(ax, g, n)) for n in range(6)] == [
        "B(2)A(4,4)", "B(1)B(4)A(1,0)", "B(0)B(3)A(2,1)", "CB(2)A(4,3)", "CB(1)A(8,7)",
        "CB(0)B(8)A(1.14286,0)"]


def test_condition_star_means_always():
    g = parse_grammar(["A(x) : * -> A(x+1)"], {})
    assert to_text(rewrite(parse_axiom("A(0)", {}), g, 3)) == "A(3)"


def test_context_sensitive_signal_propagation():
    # ABOP 1.8: a signal b travels along a filament of a's.
    g = parse_grammar(["b < a -> b", "b -> a"], {})
    assert [to_text(rewrite("baaaa", g, n)) for n in range(5)] == [
        "baaaa", "abaaa", "aabaa", "aaaba", "aaaab"]


def test_right_context_and_bracket_aware_matching():
    # Right context skips a side branch; left context skips a finished branch and
    # the start of the branch it is in.
    g = parse_grammar(["a > c -> X"], {})
    assert to_text(rewrite("a[b]c", g, 1)) == "X[b]c"
    g = parse_grammar(["a < c -> X"], {})
    assert to_text(rewrite("a[b]c", g, 1)) == "a[b]X"
    assert to_text(rewrite("a[c]", g, 1)) == "a[X]"
    assert to_text(rewrite("ab[c]", g, 1)) == "ab[c]"  # b, not a, precedes the branch
    g = parse_grammar(["a > c -> X"], {})
    assert to_text(rewrite("a]c", g, 1)) == "a]c"  # the branch ends: no right neighbour


def test_ignore_list_in_context_matching():
    g = parse_grammar(["b < a -> b", "b -> a"], {}, ignore="+-F")
    assert to_text(rewrite("b+F-a", g, 1)) == "a+F-b"
    g = parse_grammar(["b < a -> b", "b -> a"], {})
    assert to_text(rewrite("b+F-a", g, 1)) == "a+F-a"


def test_parametric_context():
    g = parse_grammar(["A(x) < B(y) > C(z) -> B(x+y+z)"], {})
    assert to_text(rewrite(parse_axiom("A(1)B(2)C(3)", {}), g, 1)) == "A(1)B(6)C(3)"


def test_stochastic_is_reproducible_and_seed_dependent():
    g = parse_grammar(["F -> F[+F]F : 1/3", "F -> F[-F]F : 1/3", "F -> FF : 1/3"], {})
    a = to_text(rewrite("F", g, 5, seed=1))
    assert a == to_text(rewrite("F", g, 5, seed=1))
    others = {to_text(rewrite("F", g, 5, seed=s)) for s in range(2, 8)}
    assert len(others | {a}) > 1
    assert set(a) <= set("F[+-]")


def test_probabilities_must_sum_to_one():
    with pytest.raises(SpecError, match=r"lsystem\.rules\[1, 2\]: the probabilities for 'F' sum to 0\.9"):
        parse_grammar(["F -> F : 0.5", "F -> FF : 0.4"], {})
    parse_grammar(["F -> F : 0.5", "F -> FF : 0.5000000000001"], {})  # within 1e-9


def test_math_error_names_rule_and_module():
    g = parse_grammar(["A(x) -> A(1/x)"], {})
    with pytest.raises(SpecError, match=r"lsystem\.rules\[1\] 'A\(x\) -> A\(1/x\)': math error "
                       r"rewriting module A\(0\) at iteration 1"):
        rewrite(parse_axiom("A(0)", {}), g, 1)


def test_defines_are_usable_in_rules():
    g = parse_grammar(["A(l) -> F(l)A(l*r1)"], {"r1": 0.5})
    assert to_text(rewrite(parse_axiom("A(8)", {}), g, 3)) == "F(8)F(4)F(2)A(1)"


def test_growth_guard_is_exact_for_d0l_and_early_otherwise():
    from fabricate.lsystem import GrowthLimit
    g = parse_grammar(["F -> F[+F]F[-F]F"], {})
    with pytest.raises(GrowthLimit, match=r"12 iterations would derive 610,351,561 modules.*"
                       r"use at most 8 iterations"):
        rewrite("F", g, 12, max_modules=1_000_000)
    g = parse_grammar(["A(x) -> A(x)A(x)"], {})
    with pytest.raises(GrowthLimit, match=r"use at most 10 iterations"):
        rewrite(parse_axiom("A(1)", {}), g, 30, max_modules=1024)


def test_derivations_step_by_step_equal_rewrite():
    g = parse_grammar(["F -> F[+F]F : 0.5", "F -> F[-F]F : 0.5"], {})
    gen = derivations("F", g, 4)
    steps = [to_text(next(gen)) for _ in range(4)]
    assert steps[3] == to_text(rewrite("F", g, 3, seed=4))
