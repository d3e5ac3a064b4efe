"""The 3D turtle of ABOP (ch. 1.5, 2.2, 5.1): reads modules, draws segments and polygons.

State: position P, the orthonormal frame H (heading), L (left), U (up) with
H × L = U, the radius, the colour index. Symbols (``a`` an optional argument):

======== ==============================================================
F(l) G(l) draw a segment of length l (default: step · step_scale^n)
f(l) g(l) move without drawing
+(a) -(a) rotate about U; ``+`` turns H towards L (left)
&(a) ^(a) rotate about L; ``&`` pitches H down, towards -U
\\(a) /(a) rotate about H; ``\\`` rolls L towards U
|         turn 180° about U
$         roll about H until L is horizontal (L = V × H / |V × H|, V = +z)
[ ]       push / pop the whole state
!(w)      radius := w; bare ``!`` multiplies the radius by width_scale
'(n)      colour index := n; bare ``'`` adds one
%         cut: skip the rest of the current branch (to its ``]``)
{ . }     polygon: ``{`` starts it at P, ``.`` and every move add P as a vertex,
          ``}`` closes it
======== ==============================================================

Tropism (ABOP 2.2): after each drawn segment, H is rotated towards T about
H × T by the angle e · |H × T| (radians), L and U with it.
Every other symbol is ignored.
"""

from __future__ import annotations

import math
from itertools import repeat

import numpy as np

from .errors import SpecError
from .lsystem import Modules
from .segments import Polygons, Segments
from .spec import Turtle

_DRAW = frozenset("FG")
_MOVE = frozenset("fg")


def interpret(modules: Modules, turtle: Turtle, angle: float,
              iterations: int) -> tuple[Segments, Polygons]:
    """Draw ``modules`` with the turtle settings ``turtle``.

    Parameters
    ----------
    modules : str or list of (symbol, args)
        The derived string.
    angle : float
        Default turn angle in degrees for ``+ - & ^ \\ /``.
    iterations : int
        How often the string was rewritten: bare F steps ``step · step_scale**iterations``.

    Returns
    -------
    (Segments, Polygons)
        One segment per F/G, in drawing order; all in section 0.
    """
    step = turtle.step * turtle.step_scale ** iterations
    ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    px = py = pz = 0.0
    hx, hy, hz = turtle.heading
    ux, uy, uz = turtle.up
    lx, ly, lz = uy * hz - uz * hy, uz * hx - ux * hz, ux * hy - uy * hx  # L = U × H
    tx, ty, tz = turtle.tropism
    elasticity = turtle.elasticity if (tx or ty or tz) else 0.0
    radius, width_scale = turtle.radius, turtle.width_scale
    depth = color = 0
    stack: list[tuple] = []
    out: list[float] = []
    attrs: list[tuple[float, int, int]] = []
    polys: list[list[tuple[float, float, float]]] = []  # open polygons, innermost last
    done_polys: list[tuple[list[tuple[float, float, float]], int, int]] = []
    skipping = 0  # > 0 while cutting (%): bracket nesting inside the cut branch, plus one

    items = zip(modules, repeat(())) if isinstance(modules, str) else modules
    for pos, (ch, args) in enumerate(items):
        if skipping:
            if ch == "[":
                skipping += 1
                continue
            if ch != "]":
                continue
            skipping -= 1
            if skipping:
                continue
            # fall through: this ']' closes the branch that was cut
        if ch in _DRAW or ch in _MOVE:
            d = args[0] if args else step
            qx, qy, qz = px + d * hx, py + d * hy, pz + d * hz
            if ch in _DRAW:
                out += (px, py, pz, qx, qy, qz)
                attrs.append((radius, depth, color))
            px, py, pz = qx, qy, qz
            if polys:
                polys[-1].append((px, py, pz))
            if elasticity and ch in _DRAW:
                # torque H × T; rotate the frame about it by e·|H × T|
                ax, ay, az = hy * tz - hz * ty, hz * tx - hx * tz, hx * ty - hy * tx
                norm = math.sqrt(ax * ax + ay * ay + az * az)
                if norm > 1e-12:
                    a = elasticity * norm
                    ax, ay, az = ax / norm, ay / norm, az / norm
                    hx, hy, hz = _rotate(hx, hy, hz, ax, ay, az, a)
                    lx, ly, lz = _rotate(lx, ly, lz, ax, ay, az, a)
                    ux, uy, uz = _rotate(ux, uy, uz, ax, ay, az, a)
        elif ch in "+-&^\\/":
            if args:
                r = math.radians(args[0])
                c, s = math.cos(r), math.sin(r)
            else:
                c, s = ca, sa
            if ch in "-^/":
                s = -s
            if ch in "+-":
                hx, hy, hz, lx, ly, lz = (hx * c + lx * s, hy * c + ly * s, hz * c + lz * s,
                                          lx * c - hx * s, ly * c - hy * s, lz * c - hz * s)
            elif ch in "&^":
                hx, hy, hz, ux, uy, uz = (hx * c - ux * s, hy * c - uy * s, hz * c - uz * s,
                                          ux * c + hx * s, uy * c + hy * s, uz * c + hz * s)
            else:
                lx, ly, lz, ux, uy, uz = (lx * c + ux * s, ly * c + uy * s, lz * c + uz * s,
                                          ux * c - lx * s, uy * c - ly * s, uz * c - lz * s)
        elif ch == "[":
            stack.append((px, py, pz, hx, hy, hz, lx, ly, lz, ux, uy, uz, radius, color))
            depth += 1
        elif ch == "]":
            if not stack:
                raise SpecError(f"derived string: ']' at module {pos + 1} closes no '['")
            px, py, pz, hx, hy, hz, lx, ly, lz, ux, uy, uz, radius, color = stack.pop()
            depth -= 1
        elif ch == "!":
            if args:
                if not args[0] > 0:
                    raise SpecError(f"derived string: !({args[0]:g}) at module {pos + 1}: "
                                    "the radius must be greater than 0")
                radius = args[0]
            else:
                radius *= width_scale
        elif ch == "|":
            hx, hy, hz, lx, ly, lz = -hx, -hy, -hz, -lx, -ly, -lz
        elif ch == "$":
            # L = V × H with V = +z; U = H × L
            nlx, nly = -hy, hx
            norm = math.hypot(nlx, nly)
            if norm > 1e-12:
                lx, ly, lz = nlx / norm, nly / norm, 0.0
                ux, uy, uz = hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx
        elif ch == "'":
            color = int(args[0]) if args else color + 1
        elif ch == "%":
            skipping = 1
        elif ch == "{":
            polys.append([(px, py, pz)])
        elif ch == ".":
            if polys:
                polys[-1].append((px, py, pz))
        elif ch == "}":
            if polys:
                done_polys.append((polys.pop(), depth, color))

    ends = np.array(out, dtype=np.float64).reshape(-1, 2, 3)
    at = np.array(attrs, dtype=np.float64).reshape(-1, 3)
    n = len(at)
    seg = Segments(
        start=np.ascontiguousarray(ends[:, 0]),
        end=np.ascontiguousarray(ends[:, 1]),
        radius=np.ascontiguousarray(at[:, 0]),
        depth=at[:, 1].astype(np.int64),
        section=np.zeros(n, dtype=np.int64),
        color=at[:, 2].astype(np.int64),
    )
    return seg, _polygons(done_polys)


def _rotate(x: float, y: float, z: float, ax: float, ay: float, az: float,
            a: float) -> tuple[float, float, float]:
    """Rodrigues' rotation of (x, y, z) about the unit axis (ax, ay, az) by ``a`` radians."""
    c, s = math.cos(a), math.sin(a)
    dot = (x * ax + y * ay + z * az) * (1.0 - c)
    cx, cy, cz = ay * z - az * y, az * x - ax * z, ax * y - ay * x
    return (x * c + cx * s + ax * dot, y * c + cy * s + ay * dot, z * c + cz * s + az * dot)


def _polygons(found: list[tuple[list[tuple[float, float, float]], int, int]]) -> Polygons:
    verts: list[np.ndarray] = []
    offsets, depth, color = [0], [], []
    for pts, d, c in found:
        p = np.array(pts, dtype=np.float64)
        # drop repeated points (a '.' right after a move records the same vertex twice)
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9
        p = p[keep]
        if len(p) > 1 and np.linalg.norm(p[0] - p[-1]) <= 1e-9:
            p = p[:-1]
        if len(p) < 3:
            continue
        verts.append(p)
        offsets.append(offsets[-1] + len(p))
        depth.append(d)
        color.append(c)
    if not verts:
        return Polygons.empty()
    return Polygons(np.vstack(verts), np.array(offsets, dtype=np.int64),
                    np.array(depth, dtype=np.int64), np.zeros(len(depth), dtype=np.int64),
                    np.array(color, dtype=np.int64))
