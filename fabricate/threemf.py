"""3MF packages (core spec, base materials) written with numpy and deflated by ISA-L.

The model's XML is formatted a chunk of rows at a time: each row (a vertex, a
triangle) is laid out as a fixed-width table of characters with a mask of the ones
kept, so a million numbers cost a few array operations instead of a million
format calls. lib3mf wrote the same package on one thread in 3.9-4.5 s for the
flower n = 7 (2.26M triangles), 1.6 s of it zlib at level 1; this takes 1.7-1.8 s,
0.35 s of it ISA-L's deflate. lib3mf still reads every package back in the tests,
in strict mode.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from isal import isal_zlib

from .errors import FabricateError

ROWS = 1 << 15  # rows formatted at a time: their tables stay in the caches

CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MODEL_TYPE = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"
THUMBNAIL_TYPE = "http://schemas.openxmlformats.org/package/2006/relationships/metadata/thumbnail"
CORE_METADATA = {"Title", "Designer", "Description", "Copyright", "LicenseTerms", "Rating",
                 "CreationDate", "ModificationDate", "Application"}
_PREFIX = "fabricate"  # of metadata names outside the core's set


@dataclass(frozen=True)
class Part:
    """One mesh object: (n, 3) float32-valued positions, (f, 3) int64 faces, and
    (f,) int64 palette indices per triangle or None (no colour)."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None


def package(parts: Sequence[Part], palette: Sequence[tuple[int, int, int]], title: str,
            metadata: dict[str, str], namespace: str,
            thumbnail: bytes | Callable[[], bytes] | None = None,
            combine: bool = False) -> bytearray:
    """The bytes of a 3MF package in millimetres holding ``parts``.

    One build item per part, or with ``combine`` one components object of all of
    them. Colours are core-spec base materials of ``palette``: each object takes its
    most common one, and only the triangles of another colour name theirs.
    ``metadata`` names outside the core's set are written in ``namespace``;
    ``thumbnail`` (PNG) becomes the package thumbnail; given as a function, it is
    called once the model is deflated, its entry being the package's last: the
    picture it is shrunk from may be drawn meanwhile.
    """
    for p in parts:
        if len(p.vertices) and np.abs(p.vertices).max() >= 1e9:
            # the 3MF Consortium's reader refuses them ("Invalid Model Coordinates")
            raise FabricateError("a vertex lies 1e9 mm or more from the origin: "
                                 "no 3MF reader takes it; scale the model down")
    coloured = bool(palette) and any(p.colors is not None for p in parts)
    head = [f'<?xml version="1.0" encoding="UTF-8"?>\n<model xmlns="{CORE}" unit="millimeter" '
            f'xml:lang="en-US" xmlns:{_PREFIX}={quoteattr(namespace)}>\n',
            _metadata("Title", title)]
    head += [_metadata(k if k in CORE_METADATA else f"{_PREFIX}:{k}", v)
             for k, v in metadata.items()]
    head.append("<resources>\n")
    if coloured:
        head.append('<basematerials id="1">\n')
        head += [f'<base name="color {i + 1}" displaycolor="#{r:02X}{g:02X}{b:02X}FF"/>\n'
                 for i, (r, g, b) in enumerate(palette)]
        head.append("</basematerials>\n")
    first = 2 if coloured else 1

    def chunks() -> Iterator[bytes]:
        yield "".join(head).encode()
        for k, part in enumerate(parts):
            name = title if len(parts) == 1 else f"{title} part {k + 1}"
            yield from _object(first + k, name, part, len(palette) if coloured else 0)
        tail = []
        ids = range(first, first + len(parts))
        if combine:
            whole = first + len(parts)
            tail.append(f'<object id="{whole}" name={quoteattr(title)} type="model">'
                        "<components>")
            tail += [f'<component objectid="{i}"/>' for i in ids]
            tail.append("</components></object>\n")
            ids = range(whole, whole + 1)
        tail.append("</resources>\n<build>\n")
        tail += [f'<item objectid="{i}"/>\n' for i in ids]
        tail.append("</build>\n</model>\n")
        yield "".join(tail).encode()

    rels = ['<?xml version="1.0" encoding="UTF-8"?>\n<Relationships xmlns="http://schemas.'
            'openxmlformats.org/package/2006/relationships">\n'
            f'<Relationship Type="{MODEL_TYPE}" Target="/3D/3dmodel.model" Id="rel0"/>\n']
    if thumbnail:
        rels.append(f'<Relationship Type="{THUMBNAIL_TYPE}" Target="/Metadata/thumbnail.png" '
                    'Id="rel1"/>\n')
    rels.append("</Relationships>\n")
    types = ('<?xml version="1.0" encoding="UTF-8"?>\n<Types xmlns="http://schemas.'
             'openxmlformats.org/package/2006/content-types">\n'
             '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.'
             'relationships+xml"/>\n'
             '<Default Extension="model" ContentType="application/vnd.ms-package.'
             '3dmanufacturing-3dmodel+xml"/>\n'
             '<Default Extension="png" ContentType="image/png"/>\n</Types>\n')
    entries = [("[Content_Types].xml", [types.encode()]), ("_rels/.rels", ["".join(rels).encode()]),
               ("3D/3dmodel.model", chunks())]
    if thumbnail:
        entries.append(("Metadata/thumbnail.png", _late(thumbnail)))
    return _zip(entries)


def _late(data: bytes | Callable[[], bytes]) -> Iterator[bytes]:
    """An entry's bytes, asked for only once the entries before it are written."""
    yield bytes(data() if callable(data) else data)


def _metadata(name: str, value: str) -> str:
    return f"<metadata name={quoteattr(name)}>{escape(value)}</metadata>\n"


def escape(text: str) -> str:
    """``text`` as XML character data, control characters (not allowed in XML 1.0)
    as U+FFFD (xml.sax.saxutils's import pulls in urllib: 25 ms)."""
    text = _CONTROL.sub("\ufffd", text)
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")


def quoteattr(text: str) -> str:
    """``text`` as a double-quoted XML attribute value."""
    return '"' + escape(text).replace('"', "&quot;") + '"'


def _object(ident: int, name: str, part: Part, colours: int) -> Iterator[bytes]:
    """The XML of one mesh object, a chunk of rows at a time; ``colours``: the
    palette's size, 0 without colour."""
    col = None
    attrs = ""
    if colours and part.colors is not None and len(part.faces):
        col = np.asarray(part.colors, dtype=np.int64) % colours
        default = int(np.argmax(np.bincount(col, minlength=colours)))
        attrs = f' pid="1" pindex="{default}"'
    yield (f'<object id="{ident}" name={quoteattr(name)} type="model"{attrs}>\n'
           "<mesh>\n<vertices>\n").encode()
    v = np.asarray(part.vertices, dtype=np.float32).astype(np.float64)
    for lo in range(0, len(v), ROWS):
        yield _vertex_rows(v[lo:lo + ROWS])
    yield b"</vertices>\n<triangles>\n"
    f = np.asarray(part.faces, dtype=np.int64)
    for lo in range(0, len(f), ROWS):
        mine = None if col is None else col[lo:lo + ROWS]
        yield _triangle_rows(f[lo:lo + ROWS], mine, None if col is None else default)
    yield b"</triangles>\n</mesh>\n</object>\n"


def _vertex_rows(v: np.ndarray) -> bytes:
    """``<vertex .../>`` rows of (k, 3) float64 positions holding float32 values."""
    return _rows([b"<vertex", *_attributes(decimals(v.ravel()), ("x", "y", "z")), b"/>\n"],
                 len(v))


def _triangle_rows(f: np.ndarray, col: np.ndarray | None, default: int | None) -> bytes:
    """``<triangle .../>`` rows of (k, 3) int64 faces; where ``col`` (k,) differs from
    ``default`` the row names its base material."""
    parts = [b"<triangle", *_attributes(integers(f.ravel()), ("v1", "v2", "v3"))]
    if col is not None:
        other = col != default
        if other.any():
            c, k = integers(col)
            parts += [(b' pid="1" p1="', other), (c, k & other[:, None]), (b'"', other)]
    parts.append(b"/>\n")
    return _rows(parts, len(f))


def _attributes(text: tuple[np.ndarray, np.ndarray], names: Sequence[str]) -> list:
    """:func:`_rows` parts of one attribute a name, from the fields ``text`` (chars and
    keep, (k n, w) each, as :func:`integers` and :func:`decimals` give them) of a row's
    ``n`` values one after another."""
    chars, keep = (a.reshape(-1, len(names), a.shape[1]) for a in text)
    parts: list = []
    for i, name in enumerate(names):
        parts += [f' {name}="'.encode(), (chars[:, i], keep[:, i]), b'"']
    return parts


def _rows(parts: list, k: int) -> bytes:
    """``k`` rows, each the concatenation of ``parts``: bytes (in every row), (bytes,
    (k,) bool rows that have them), or (chars (k, w) uint8, keep (k, w) bool) fields."""
    cs, ks = [], []
    for p in parts:
        if isinstance(p, bytes):
            p = (p, None)
        if isinstance(p[0], bytes):
            row = np.frombuffer(p[0], dtype=np.uint8)
            cs.append(np.broadcast_to(row, (k, len(row))))
            ks.append(np.broadcast_to(True if p[1] is None else p[1][:, None], (k, len(row))))
        else:
            cs.append(p[0])
            ks.append(p[1])
    return np.concatenate(cs, axis=1)[np.concatenate(ks, axis=1)].tobytes()


_FOUR = np.arange(10_000)
# the ASCII digits of 0000..9999, four bytes each
_DIGITS4 = np.ascontiguousarray(
    (_FOUR[:, None] // [1000, 100, 10, 1] % 10 + 48).astype(np.uint8)).view(np.uint32)[:, 0]
# trailing zeros of 0000..9999
_TRAILING4 = sum((_FOUR % 10 ** k == 0).astype(np.int64) for k in range(1, 5))


def _four(n: np.ndarray) -> np.ndarray:
    """(k, 4) uint8 ASCII digits of (k,) int64 0 <= n < 10,000, zero-padded."""
    return _DIGITS4[n].view(np.uint8).reshape(-1, 4)


def integers(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decimal text of (k,) int64 n >= 0: (k, w) uint8 ASCII digits, right-aligned,
    and (k, w) bool, the digits to keep (no leading zeros)."""
    top = int(n.max()) if len(n) else 0
    w = len(str(top))
    groups = -(-w // 4)
    chars = np.empty((len(n), 4 * groups), dtype=np.uint8)
    rest = n
    for g in range(groups - 1, -1, -1):
        rest, four = np.divmod(rest, 10_000)
        chars[:, 4 * g:4 * g + 4] = _four(four)
    chars = chars[:, 4 * groups - w:]
    keep = np.empty(chars.shape, dtype=bool)
    keep[:, -1] = True
    for i in range(1, w):  # the digit for 10^i is kept where n >= 10^i
        keep[:, w - 1 - i] = n >= 10 ** i
    return chars, keep


def decimals(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decimal text of (k,) float64 holding float32 values of magnitude below 1e9:
    nine significant digits, positional, trailing zeros dropped, which a float32
    reader reads back exactly (nine digits are float32's round-trip bound).
    Returns (k, w) uint8 characters and (k, w) bool, the ones to keep.

    The table's columns: a sign; ``0.`` and up to ``z`` zeros, for numbers below 1;
    then the nine digits, with a point after any of the first ``p`` for numbers from
    1 on (``z`` and ``p`` the most this chunk needs). A row keeps what its number has.
    """
    a = np.abs(v)
    nz = a > 0
    with np.errstate(divide="ignore"):
        e = np.floor(np.log10(np.where(nz, a, 1.0))).astype(np.int64)  # a in [10^e, 10^(e+1))
    e = np.clip(e, -_E, _E - 10)
    e -= nz & (a < _POW[e + _E])  # log10 rounded across a power of ten
    e += a >= _POW[e + 1 + _E]
    m = np.rint(a * _POW[8 - e + _E]).astype(np.int64)  # the nine digits
    lo4, rest = np.divmod(m, 10_000)[::-1]
    top, mid4 = np.divmod(rest, 10_000)
    digits = np.empty((len(v), 9), dtype=np.uint8)
    digits[:, 0] = top + 48
    digits[:, 1:5], digits[:, 5:] = _four(mid4), _four(lo4)
    trailing = np.where(lo4 != 0, _TRAILING4[lo4],
                        4 + np.where(mid4 != 0, _TRAILING4[mid4], 4 + (top == 0)))
    last = 8 - trailing  # the last digit that is not a zero, -1 for 0
    small = e < 0
    upto = np.maximum(e, last)  # the digits up to here are written
    p = max(int(e.max()), 0) + 1  # digits before the point, at most
    z = max(-int(e.min()) - 1, 0)  # zeros after the point, at most
    chars = np.empty((len(v), 3 + z + 9 + p), dtype=np.uint8)
    keep = np.empty(chars.shape, dtype=bool)
    # column by column: each a long one-dimensional step (a row of 9 is too short
    # for numpy's loops)
    chars[:, 0], keep[:, 0] = ord("-"), v < 0
    chars[:, 1], chars[:, 2], chars[:, 3:3 + z] = ord("0"), ord("."), ord("0")
    keep[:, 1], keep[:, 2] = small, small
    for i in range(z):
        keep[:, 3 + i] = i < -e - 1
    # d0 [.] d1 [.] ... d(p-1) [.] dp .. d8
    at = 3 + z
    chars[:, at:at + 2 * p:2] = digits[:, :p]
    chars[:, at + 1:at + 2 * p:2] = ord(".")
    chars[:, at + 2 * p:] = digits[:, p:]
    for j in range(9):
        keep[:, at + 2 * j if j < p else at + p + j] = j <= upto
        if j < p:
            keep[:, at + 2 * j + 1] = (e == j) & (last > j)
    return chars, keep


_E = 60  # powers of ten from 1e-60 to 1e60: float32's range and some
_POW = 10.0 ** np.arange(-_E, _E + 1)


def _zip(entries: Sequence[tuple[str, object]]) -> bytearray:
    """A ZIP archive of (name, iterable of bytes) entries, each deflated (ISA-L level 1,
    deterministic: the same content gives the same bytes) and dated 1980-01-01."""
    out = bytearray()
    central = []
    for name, chunks in entries:
        raw = name.encode()
        at = len(out)
        out += b"\0" * (30 + len(raw))  # the local header, filled in once the sizes are known
        deflate = isal_zlib.compressobj(1, isal_zlib.DEFLATED, -15)
        crc = size = 0
        for chunk in chunks:
            crc = isal_zlib.crc32(chunk, crc)
            size += len(chunk)
            out += deflate.compress(chunk)
        out += deflate.flush()
        packed = len(out) - at - 30 - len(raw)
        if max(size, len(out)) >= 0xFFFFFFFF:
            raise FabricateError(f"the 3MF's {name} is over 4 GiB: build fewer iterations "
                                 "or a larger min radius")
        # version 2.0, no flags, deflate, 00:00 on 1980-01-01 (DOS date 0x21)
        fields = (20, 0, 8, 0, 0x21, crc, packed, size, len(raw))
        struct.pack_into("<IHHHHHIIIHH", out, at, 0x04034B50, *fields, 0)
        out[at + 30:at + 30 + len(raw)] = raw
        central.append(struct.pack("<IH", 0x02014B50, 20) +
                       struct.pack("<HHHHHIIIHHHHHII", *fields, 0, 0, 0, 0, 0, at) + raw)
    start = len(out)
    for c in central:
        out += c
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(central), len(central),
                       len(out) - start, start, 0)
    return out
