import math

import pytest

from fabricate.errors import SpecError
from fabricate.expr import compile_expr, constant


def ev(text, **params):
    names = list(params)
    return compile_expr(text, names, {"r1": 0.9}, "rule 1")([params[n] for n in names])


@pytest.mark.parametrize("text, value", [
    ("1 + 2 * 3", 7), ("(1 + 2) * 3", 9), ("2 ^ 3 ^ 2", 512), ("2 ** 3", 8), ("-2 ^ 2", -4),
    ("10 / 4", 2.5), ("-(3 - 5)", 2), ("r1 * 10", 9.0), ("1 < 2", 1), ("2 <= 1", 0),
    ("1 == 1 and 2 != 3", 1), ("0 or 0", 0), ("not 0", 1), ("1 && !0", 1), ("0 || 1", 1),
    ("sin(30)", 0.5), ("cos(60)", 0.5), ("tan(45)", 1), ("asin(1)", 90), ("acos(0)", 90),
    ("atan(1)", 45), ("atan2(1, 1)", 45), ("sqrt(16)", 4), ("exp(0)", 1), ("log(1)", 0),
    ("abs(-3)", 3), ("floor(2.7)", 2), ("ceil(2.1)", 3), ("min(3, 1, 2)", 1), ("max(3, 1)", 3),
    ("1.5e2", 150), (".5", 0.5),
])
def test_values(text, value):
    assert constant(text, {"r1": 0.9}, "x") == pytest.approx(value)


def test_parameters_by_position():
    assert ev("x * 2 + y", x=3.0, y=1.0) == 7.0
    assert ev("x >= 1 and y < 1", x=1.0, y=0.5) == 1.0


@pytest.mark.parametrize("text, match", [
    ("__import__('os')", r"unexpected '''"),
    ("a.b", r"unexpected '\.' at position 2"),
    ("open(1)", r"unknown function 'open'"),
    ("x.__class__", r"unexpected '\.'"),
    ("y + 1", r"unknown name 'y' \(known: x, r1"),
    ("x +", r"expression ends too early"),
    ("(x", r"expected '\)'"),
    ("x)", r"unexpected '\)' at position 2"),
    ("sin(1, 2)", r"sin\(\) takes 1 argument"),
    ("sqrt", r"function 'sqrt' needs arguments"),
    ("x[0]", r"unexpected '\['"),
    ("lambda: 1", r"unexpected ':'"),
])
def test_refused(text, match):
    with pytest.raises(SpecError, match=match):
        compile_expr(text, ["x"], {"r1": 0.9}, "rule 1")


def test_math_errors_are_spec_errors():
    with pytest.raises(SpecError, match=r"math error"):
        constant("sqrt(-1)", {}, "lsystem.define.k")
    f = compile_expr("1 / x", ["x"], {}, "rule 1")
    with pytest.raises(ZeroDivisionError):
        f([0.0])  # the rewriter turns this into a SpecError naming the rule and module
    assert math.isclose(f([4.0]), 0.25)
