"""3MF packages (core spec, base materials) written with numpy and deflated by ISA-L.

The model's XML is formatted a chunk of rows at a time: each row (a vertex, a
triangle) is laid out as a fixed-width table of four-byte words, the characters a
row does not use left NUL and filtered out at the end, so a million numbers cost a
few array operations instead of a million format calls. lib3mf wrote the same
package on one thread in 3.9-4.5 s for the flower n = 7 (2.26M triangles), 1.6 s of
it zlib at level 1; this takes 1.07-1.18 s, about 0.3 s of it ISA-L's deflate (with
a character table and a mask of the characters kept, 1.7-1.8 s). lib3mf still reads
every package back in the tests, in strict mode.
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
    cols: list = []
    for i, name in enumerate("xyz"):
        # the sign shares the attribute's opening word: ``<vertex x="`` and ``" y="``
        # leave room for it
        *head, last = _words(f'<vertex {name}="' if i == 0 else f'" {name}="')
        cols += [*head, np.where(v[:, i] < 0, last | _MINUS << (8 * _used(last)), last)]
        cols += decimals(v[:, i])
    return _text(cols + _words('"/>\n'), len(v))


def _triangle_rows(f: np.ndarray, col: np.ndarray | None, default: int | None) -> bytes:
    """``<triangle .../>`` rows of (k, 3) int64 faces; where ``col`` (k,) differs from
    ``default`` the row names its base material."""
    groups = _groups(int(f.max()) if len(f) else 0)
    cols: list = []
    for i in range(3):
        cols += _words('<triangle v1="' if i == 0 else f'" v{i + 1}="')
        cols += integers(f[:, i], groups)
    end = _words('"/>\n')
    if col is not None:
        other = col != default
        if other.any():
            cols += [np.where(other, w, _NONE) for w in _words('" pid="1" p1="')]
            cols += [np.where(other, w, _NONE) for w in integers(col)]
    return _text(cols + end, len(f))


def _words(text: str) -> list[np.uint32]:
    """``text`` (ASCII) in four-byte words, the last padded with NUL bytes."""
    raw = text.encode()
    return [np.frombuffer(raw[i:i + 4].ljust(4, b"\0"), dtype=np.uint32)[0]
            for i in range(0, len(raw), 4)]


def _used(word: np.uint32) -> int:
    """How many of ``word``'s bytes hold text (the rest are NUL padding)."""
    return len(word.tobytes().rstrip(b"\0"))


def _text(cols: list, k: int) -> bytes:
    """``k`` rows of text, each the concatenation of ``cols``' four-byte words (a word,
    the same in every row, or a (k,) uint32 array of them), NUL bytes left out."""
    table = np.empty((k, len(cols)), dtype=np.uint32)
    for j, c in enumerate(cols):
        table[:, j] = c
    # a byte filter in C: a boolean mask over a character table took 2.5 times as long
    return table.tobytes().translate(None, b"\0")


_N = np.arange(10_000)
_PLACES = _N[:, None] // [1000, 100, 10, 1] % 10  # the four digits of 0000..9999


def _table(chars: np.ndarray) -> np.ndarray:
    """(10000,) uint32 words of (10000, 4) characters."""
    return np.ascontiguousarray(chars.astype(np.uint8)).view(np.uint32)[:, 0].copy()


# the four digits of 0000..9999: all of them; without leading zeros (0: none, "0" in
# _LAST, a whole number's last group); without trailing zeros (a fraction's last)
_FULL = _table(_PLACES + 48)
_LEAD = _table(np.where(_N[:, None] < [1000, 100, 10, 1], 0, _PLACES + 48))
_LAST = _LEAD.copy()
_LAST[0] = _FULL[0] & np.uint32(0xFF000000)  # the 4th byte: little-endian's highest
_TRAIL = _table(np.where(_N[:, None] % [10_000, 1000, 100, 10] == 0, 0, _PLACES + 48))
_NONE = np.uint32(0)
_MINUS = np.uint32(ord("-"))
_POINT = _words(".")[0]
_POW10 = 10 ** np.arange(19, dtype=np.int64)


def _groups(top: int) -> int:
    """How many groups of four digits the decimal digits of ``top`` >= 0 fill."""
    return -(-len(str(top)) // 4)


def integers(n: np.ndarray, groups: int | None = None) -> list[np.ndarray]:
    """Decimal text of (k,) int64 0 <= n < 10^16 as (k,) uint32 words of four
    characters, the most significant first, leading zeros as NUL bytes. ``groups``:
    how many words (at least those of n's largest)."""
    if groups is None:
        groups = _groups(int(n.max()) if len(n) else 0)
    out = []
    above: np.ndarray | None = None  # a group before this one is not 0
    for g in range(groups - 1, -1, -1):
        four = n // _POW10[4 * g] % 10_000 if g else n % 10_000
        lead = _LAST if g == 0 else _LEAD
        if above is None:
            out.append(lead[four])
            above = four > 0
        else:
            out.append(np.where(above, _FULL[four], lead[four]))
            above |= four > 0
    return out


def decimals(v: np.ndarray) -> list[np.ndarray]:
    """Decimal text of (k,) float64 holding float32 values of magnitude below 1e9:
    nine significant digits, positional, trailing zeros dropped, which a float32
    reader reads back exactly (nine digits are float32's round-trip bound), without
    the sign. Returns (k,) uint32 words of four characters, NUL bytes left out.

    The words: the whole part's groups of four digits, as :func:`integers`; the
    point; the fraction's groups, as many as this chunk's smallest number needs.
    """
    a = np.abs(v)
    nz = a > 0
    with np.errstate(divide="ignore"):
        e = np.floor(np.log10(np.where(nz, a, 1.0))).astype(np.int64)  # a in [10^e, 10^(e+1))
    e = np.clip(e, -_E, _E - 10)
    e -= nz & (a < _POW[e + _E])  # log10 rounded across a power of ten
    e += a >= _POW[e + 1 + _E]
    m = np.rint(a * _POW[8 - e + _E]).astype(np.int64)  # the nine digits: a = m 10^(e-8)
    places = 8 - e  # of m's digits, after the point
    whole, frac = np.divmod(m, _POW10[np.minimum(places, 9)])
    width = 4 * -(-int(places[nz].max()) // 4) if nz.any() else 0  # fraction digits
    if width <= 16:
        # the fraction as a fixed-point integer of ``width`` digits: below 10^16
        fixed = frac * _POW10[width - np.where(nz, places, width)]
        fours = [fixed // _POW10[width - 4 * (j + 1)] % 10_000 for j in range(width // 4)]
    else:  # numbers below 1e-8: each group from m's digits that fall in it
        fours = []
        for j in range(width // 4):
            shift = places - 4 * (j + 1)  # m's digits below this group's last
            fours.append(frac * _POW10[np.clip(-shift, 0, 4)]
                         // _POW10[np.clip(shift, 0, 18)] % 10_000)
    out = integers(whole)
    after = np.zeros(len(v), dtype=bool)  # a later group is not 0
    words = []
    for four in fours[::-1]:
        words.append(np.where(after, _FULL[four], _TRAIL[four]))
        after |= four > 0
    return out + [np.where(after, _POINT, _NONE)] + words[::-1]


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
