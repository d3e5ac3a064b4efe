"""The 3D turtle of ABOP (ch. 1.5): reads a module string, draws :class:`Segments`.

State: position P and the orthonormal frame H (heading), L (left), U (up),
H × L = U. ``+``/``-`` rotate about U (``+`` turns H towards L), ``&``/``^``
about L (``&`` pitches H down, towards -U), ``\\``/``/`` about H (``\\`` rolls
L towards U), ``|`` turns 180° about U. ``[``/``]`` push and pop the whole
state, radius included. ``F``/``G`` draw, ``f``/``g`` move; every other symbol
is ignored.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import SpecError
from .segments import Segments
from .spec import Turtle


def interpret(modules: str, turtle: Turtle, angle: float, iterations: int) -> Segments:
    """Draw ``modules`` with the turtle settings ``turtle``.

    Parameters
    ----------
    modules : str
        The derived string.
    angle : float
        Turn angle in degrees for ``+ - & ^ \\ /``.
    iterations : int
        How often the string was rewritten: the step is ``step · step_scale**iterations``.

    Returns
    -------
    Segments
        One row per ``F``/``G``, all in section 0.
    """
    step = turtle.step * turtle.step_scale ** iterations
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    px = py = pz = 0.0
    hx, hy, hz = turtle.heading
    ux, uy, uz = turtle.up
    # L = U × H
    lx, ly, lz = uy * hz - uz * hy, uz * hx - ux * hz, ux * hy - uy * hx
    radius = turtle.radius
    width_scale = turtle.width_scale
    depth = 0
    stack: list[tuple] = []
    out: list[float] = []
    radii: list[float] = []
    depths: list[int] = []
    for pos, ch in enumerate(modules):
        if ch == "F" or ch == "G":
            qx, qy, qz = px + step * hx, py + step * hy, pz + step * hz
            out += (px, py, pz, qx, qy, qz)
            radii.append(radius)
            depths.append(depth)
            px, py, pz = qx, qy, qz
        elif ch == "f" or ch == "g":
            px, py, pz = px + step * hx, py + step * hy, pz + step * hz
        elif ch == "+" or ch == "-":
            sn = s if ch == "+" else -s
            hx, hy, hz, lx, ly, lz = (hx * c + lx * sn, hy * c + ly * sn, hz * c + lz * sn,
                                      lx * c - hx * sn, ly * c - hy * sn, lz * c - hz * sn)
        elif ch == "&" or ch == "^":
            sn = s if ch == "&" else -s
            hx, hy, hz, ux, uy, uz = (hx * c - ux * sn, hy * c - uy * sn, hz * c - uz * sn,
                                      ux * c + hx * sn, uy * c + hy * sn, uz * c + hz * sn)
        elif ch == "\\" or ch == "/":
            sn = s if ch == "\\" else -s
            lx, ly, lz, ux, uy, uz = (lx * c + ux * sn, ly * c + uy * sn, lz * c + uz * sn,
                                      ux * c - lx * sn, uy * c - ly * sn, uz * c - lz * sn)
        elif ch == "|":
            hx, hy, hz, lx, ly, lz = -hx, -hy, -hz, -lx, -ly, -lz
        elif ch == "[":
            stack.append((px, py, pz, hx, hy, hz, lx, ly, lz, ux, uy, uz, radius))
            depth += 1
        elif ch == "]":
            if not stack:
                raise SpecError(f"derived string: ']' at position {pos + 1} closes no '['")
            px, py, pz, hx, hy, hz, lx, ly, lz, ux, uy, uz, radius = stack.pop()
            depth -= 1
        elif ch == "!":
            radius *= width_scale
    ends = np.array(out, dtype=np.float64).reshape(-1, 2, 3)
    n = len(radii)
    return Segments(
        start=np.ascontiguousarray(ends[:, 0]),
        end=np.ascontiguousarray(ends[:, 1]),
        radius=np.array(radii, dtype=np.float64),
        depth=np.array(depths, dtype=np.int64),
        section=np.zeros(n, dtype=np.int64),
    )
