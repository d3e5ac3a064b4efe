import math

import numpy as np
import pytest

from fabricate import spec, turtle
from fabricate.errors import SpecError


def _turtle(**kw):
    text = '[lsystem]\naxiom = "F"\niterations = 0\n[turtle]\n' + "".join(
        f"{k} = {v!r}\n".replace("(", "[").replace(")", "]") for k, v in kw.items())
    return spec.loads(text).turtle


T = _turtle(step=1.0, heading=[1.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])  # H = x, U = z, L = y


def ends(s, angle=90.0, t=T, iterations=0):
    seg, _ = turtle.interpret(s, t, angle, iterations)
    return seg, np.round(seg.end, 12)


def test_left_turn_about_up():
    _, e = ends("F+F")
    assert e.tolist() == [[1, 0, 0], [1, 1, 0]]  # + turns H towards L = +y
    _, e = ends("F-F")
    assert e.tolist() == [[1, 0, 0], [1, -1, 0]]


def test_pitch_down_about_left():
    _, e = ends("F&F")
    assert e.tolist() == [[1, 0, 0], [1, 0, -1]]  # & pitches H towards -U
    _, e = ends("F^F")
    assert e.tolist() == [[1, 0, 0], [1, 0, 1]]


def test_roll_then_turn():
    # \ rolls L towards U: after a 90° roll L = +z, so + turns towards +z.
    _, e = ends("F\\F+F")
    assert e.tolist() == [[1, 0, 0], [2, 0, 0], [2, 0, 1]]
    # / rolls the other way: L = -z, + turns towards -z.
    _, e = ends("F/F+F")
    assert e.tolist() == [[1, 0, 0], [2, 0, 0], [2, 0, -1]]


def test_turn_at_30_degrees_hand_computed():
    _, e = ends("F+F", angle=30.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(e[1], [1 + c, s, 0], atol=1e-12)


def test_turn_around():
    _, e = ends("F|F")
    assert e.tolist() == [[1, 0, 0], [0, 0, 0]]


def test_brackets_restore_position_heading_and_radius():
    seg, e = ends("F[+F!F]F")
    assert e.tolist() == [[1, 0, 0], [1, 1, 0], [1, 2, 0], [2, 0, 0]]
    assert seg.depth.tolist() == [0, 1, 1, 0]
    assert seg.radius.tolist() == pytest.approx([1.0, 1.0, 0.7, 1.0])


def test_moves_without_drawing():
    seg, e = ends("FfFgG")
    assert len(seg) == 3
    assert e.tolist() == [[1, 0, 0], [3, 0, 0], [5, 0, 0]]


def test_step_scale_per_iteration():
    t = _turtle(step=9.0, step_scale=1 / 3, heading=[1.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    seg, _ = turtle.interpret("F", t, 30.0, 2)
    assert np.linalg.norm(seg.end[0] - seg.start[0]) == pytest.approx(1.0)


def test_other_symbols_are_ignored():
    seg, e = ends("FXYZ+AF")
    assert e.tolist() == [[1, 0, 0], [1, 1, 0]]


def test_unbalanced_pop_in_derived_string():
    with pytest.raises(SpecError, match=r"module 2 closes no"):
        turtle.interpret("F]", T, 90.0, 0)


def test_roll_senses_phyllotaxis_137_5():
    # H = +z, U = +x, L = U × H = -y. A 137.5° roll, then a 90° pitch down.
    t = _turtle(step=1.0, heading=[0.0, 0.0, 1.0], up=[1.0, 0.0, 0.0])
    th = math.radians(137.5)
    from fabricate.lsystem import parse_axiom
    left, _ = turtle.interpret(parse_axiom("F\\(137.5)&(90)F", {}), t, 90.0, 0)
    right, _ = turtle.interpret(parse_axiom("F/(137.5)&(90)F", {}), t, 90.0, 0)
    # \ turns L towards U: U' = U cos θ - L sin θ; & then heads along -U'.
    np.testing.assert_allclose(left.end[1], [-math.cos(th), -math.sin(th), 1.0], atol=1e-12)
    np.testing.assert_allclose(right.end[1], [-math.cos(th), math.sin(th), 1.0], atol=1e-12)


def test_arguments_of_turtle_symbols():
    from fabricate.lsystem import parse_axiom
    seg, _ = turtle.interpret(parse_axiom("F(2)+(45)!(0.25)F(1)", {}), T, 90.0, 0)
    np.testing.assert_allclose(seg.end[1], [2 + math.sqrt(0.5), math.sqrt(0.5), 0], atol=1e-12)
    assert seg.radius.tolist() == [1.0, 0.25]


def test_tropism_bends_a_stem_towards_t():
    t = _turtle(step=1.0, heading=[1.0, 0.0, 0.0], up=[0.0, 0.0, 1.0],
                tropism=[0.0, 0.0, -1.0], elasticity=0.2)
    seg, _ = turtle.interpret("F" * 12, t, 90.0, 0)
    d = seg.end - seg.start
    np.testing.assert_allclose(d[0], [1, 0, 0], atol=1e-12)  # bends after each F
    np.testing.assert_allclose(d[1], [math.cos(0.2), 0, -math.sin(0.2)], atol=1e-12)
    assert np.all(np.diff(d[:, 2]) < 0)  # ever more downward
    assert np.all(np.abs(d[:, 1]) < 1e-12)  # in the plane of H and T
    assert d[-1, 2] > -1 and d[-1, 2] < d[1, 2]


def test_dollar_makes_left_horizontal():
    t = _turtle(step=1.0, heading=[0.0, 0.0, 1.0], up=[1.0, 0.0, 0.0])
    # pitch, roll arbitrarily, then $: a following + must turn within a horizontal plane's normal
    from fabricate.lsystem import parse_axiom
    seg, _ = turtle.interpret(parse_axiom("&(30)\\(40)$+(90)F", {}), t, 90.0, 0)
    # after $ L is horizontal, so turning 90° about U leaves H = L: horizontal
    assert abs(seg.end[0][2]) < 1e-12


def test_cut_skips_rest_of_branch():
    seg, e = ends("F[+F%F[F]F]F")
    assert e.tolist() == [[1, 0, 0], [1, 1, 0], [2, 0, 0]]


def test_colour_index():
    from fabricate.lsystem import parse_axiom
    seg, _ = turtle.interpret(parse_axiom("F'F[''F]F'(7)F", {}), T, 90.0, 0)
    assert seg.color.tolist() == [0, 1, 3, 1, 7]


def test_polygon_from_moves_and_dots():
    seg, poly = turtle.interpret("{f+f+f}F{.+f.}", T, 90.0, 0)
    assert len(seg) == 1 and len(poly) == 1  # the second has two vertices: no polygon
    np.testing.assert_allclose(list(poly)[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], atol=1e-12)
