import pytest

from fabricate.errors import SpecError
from fabricate.lsystem import parse_rules, predict_counts, rewrite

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
    (" -> FF", r"no predecessor before '->'"),
    ("FG -> F", r"the predecessor 'FG' must be a single symbol"),
    ("F -> F[+F", r"'\[' at position 2 is never closed"),
    ("F -> F]+F", r"'\]' at position 2 closes no '\['"),
    ("A(x) -> A(x+1)", r"'\(' at position 2: parametric, conditional and context-sensitive"),
    ("[ -> F", r"'\[' cannot be rewritten"),
])
def test_bad_rules_name_rule_and_position(rule, match):
    with pytest.raises(SpecError, match=match):
        parse_rules([rule])


def test_duplicate_predecessor_names_both_rules():
    with pytest.raises(SpecError, match=r"rules\[2\].*a second rule for 'F' \(the first is lsystem\.rules\[1\]\)"):
        parse_rules(["F -> FF", "F -> F+F"])
