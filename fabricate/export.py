"""Writers: binary STL and 3MF (core spec, :mod:`threemf`), written atomically.

A file appears under its final name only complete: bytes go to a temporary
file in the same folder, are flushed to disk, then renamed over the target; the
files of one build are renamed together, or none is (:class:`Publication`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from . import threemf
from .mesh import Mesh, areas_normals


def remove_stale_parts(folder: Path, name: str) -> None:
    """Delete temporary files an earlier, killed run left for outputs called ``name``.*"""
    for stale in Path(folder).glob(f".{name}.*.part"):
        try:
            stale.unlink()
        except OSError:
            pass


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    with Publication() as out:
        out.add(path, data)


def _file_mode() -> int:
    """What ``open`` gives a new file: 0666 less the process's umask (read by setting
    it, once, while the module is imported)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()


class Publication:
    """Files that appear together or not at all: each written to a hidden temporary
    name beside its target and flushed to disk as it is added, all renamed onto
    their targets when the ``with`` block ends, all removed if anything fails (the
    targets then stay as they were). ``paths``: the files published, in order.

    Written as they come, a file's write goes on while the next one is still being
    made (the flower n = 7's 113 MB STL took 0.3-0.4 s, written while the 3MF was).
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []
        self.paths: list[Path] = []

    def add(self, path: Path, data: bytes) -> None:
        path = Path(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
        self._staged.append((tmp, path))
        if hasattr(os, "fchmod"):  # mkstemp's 0600 would outlive the rename
            os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    def __enter__(self) -> Publication:
        return self

    def __exit__(self, kind, value, trace) -> None:
        try:
            if kind is None:
                while self._staged:
                    tmp, path = self._staged[0]
                    os.replace(tmp, path)
                    self._staged.pop(0)
                    self.paths.append(path)
        finally:
            for tmp, _ in self._staged:  # what failed, or was not renamed
                try:
                    os.unlink(tmp)
                except FileNotFoundError:
                    pass
            self._staged.clear()


def stl_bytes(mesh: Mesh, header: str = "fabricate",
              normals: np.ndarray | None = None) -> bytearray:
    """Binary STL of ``mesh`` in millimetres (float32 positions, unit facet normals;
    ``normals`` (f, 3): the mesh's, where they were computed already)."""
    f = len(mesh.faces)
    data = bytearray(84 + 50 * f)
    data[:80] = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    data[80:84] = np.uint32(f).tobytes()
    # the records are filled in place, a chunk of faces at a time: the whole file
    # is then the only large thing this makes
    rec = np.frombuffer(data, dtype=_STL_RECORD, offset=84)
    for part, _, tri in mesh.corner_chunks():
        rec["n"][part] = areas_normals(tri)[1] if normals is None else normals[part]
        # the float32 positions are the mesh's own (Mesh.vertices are float32 values)
        rec["v"][part] = tri
    return data


_STL_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def threemf_bytes(mesh: Mesh, title: str, metadata: dict[str, str],
                  colors: np.ndarray | None = None,
                  palette: Sequence[tuple[int, int, int]] = (),
                  thumbnail: bytes | Callable[[], bytes] | None = None) -> bytearray:
    """A 3MF package with one mesh object, unit millimetre, and ``metadata`` in the model.

    ``colors`` (f,) int64 indexes ``palette`` per triangle (core-spec base materials
    with display colours); ``thumbnail`` is a PNG stored as the package thumbnail
    (or a function giving it: see threemf.package).
    """
    return threemf.package([threemf.Part(mesh.vertices, mesh.faces, colors)], palette, title,
                           metadata, METADATA_NAMESPACE, thumbnail)


def threemf_parts_bytes(parts: Sequence[Mesh], part_colors: Sequence[int],
                        palette: Sequence[tuple[int, int, int]], title: str,
                        metadata: dict[str, str],
                        thumbnail: bytes | Callable[[], bytes] | None = None) -> bytearray:
    """A 3MF whose one object is made of ``parts``, one closed mesh per colour.

    Each part is its own mesh object with its colour; a components object holds
    them all and is the single build item, so a multi-material slicer sees one
    object with one volume per filament.
    """
    objects = [threemf.Part(m.vertices, m.faces, np.full(len(m.faces), c, dtype=np.int64))
               for m, c in zip(parts, part_colors)]
    return threemf.package(objects, palette, title, metadata, METADATA_NAMESPACE, thumbnail,
                           combine=True)


METADATA_NAMESPACE = "urn:fabricate:3mf:metadata"
