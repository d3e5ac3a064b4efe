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
    seg = turtle.interpret(s, t, angle, iterations)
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
    seg = turtle.interpret("F", t, 30.0, 2)
    assert np.linalg.norm(seg.end[0] - seg.start[0]) == pytest.approx(1.0)


def test_other_symbols_are_ignored():
    seg, e = ends("FXYZ+AF")
    assert e.tolist() == [[1, 0, 0], [1, 1, 0]]


def test_unbalanced_pop_in_derived_string():
    with pytest.raises(SpecError, match=r"position 2 closes no"):
        turtle.interpret("F]", T, 90.0, 0)
