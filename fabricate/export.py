"""Writers: binary STL and 3MF (core spec, :mod:`threemf`), written atomically.

A file appears under its final name only complete: bytes go to a temporary
file in the same folder, are flushed to disk, then renamed over the target; the
files of one build are renamed together, or none is (:class:`Publication`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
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


@dataclass(frozen=True)
class Staged:
    """A file written and flushed to disk under a hidden temporary name beside its
    target ``path``, not yet renamed onto it (:func:`stage`)."""

    tmp: str
    path: Path

    def discard(self) -> None:
        """Remove the temporary file (gone already where it was published)."""
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass


def stage(path: Path, chunks: Iterable[bytes]) -> Staged:
    """``chunks`` written one after the other and flushed to disk under a hidden
    temporary name beside ``path`` (removed again if anything fails)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    staged = Staged(tmp, path)
    try:
        if hasattr(os, "fchmod"):  # mkstemp's 0600 would outlive the rename
            os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            for chunk in chunks:
                fh.write(chunk)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        staged.discard()
        raise
    return staged


class Publication:
    """Files that appear together or not at all: each written to a hidden temporary
    name beside its target and flushed to disk as it is added, all renamed onto
    their targets when the ``with`` block ends, all removed if anything fails (the
    targets then stay as they were). ``paths``: the files published, in order.

    Written as they come, a file's write goes on while the next one is still being
    made (the flower n = 7's 113 MB STL took 0.3-0.4 s, written while the 3MF was).
    A file staged elsewhere (:func:`stage`, on another thread) joins with :meth:`adopt`.
    """

    def __init__(self) -> None:
        self._staged: list[Staged] = []
        self.paths: list[Path] = []

    def add(self, path: Path, data: bytes) -> None:
        self.adopt(stage(path, [data]))

    def adopt(self, staged: Staged) -> None:
        self._staged.append(staged)

    def __enter__(self) -> Publication:
        return self

    def __exit__(self, kind, value, trace) -> None:
        try:
            if kind is None:
                while self._staged:
                    os.replace(self._staged[0].tmp, self._staged[0].path)
                    self.paths.append(self._staged.pop(0).path)
        finally:
            for staged in self._staged:  # what failed, or was not renamed
                staged.discard()
            self._staged.clear()


def stl_bytes(mesh: Mesh, header: str = "fabricate",
              normals: np.ndarray | None = None) -> bytes:
    """Binary STL of ``mesh`` (:func:`stl_chunks`) in one piece."""
    return b"".join(stl_chunks(mesh, header, normals))


def stl_chunks(mesh: Mesh, header: str = "fabricate",
               normals: np.ndarray | None = None) -> Iterator[bytes]:
    """Binary STL of ``mesh`` in millimetres (float32 positions, unit facet normals;
    ``normals`` (f, 3): the mesh's, where they were computed already), a chunk of
    faces at a time: written as it is made, the whole file is never in memory (the
    flower n = 7's is 113 MB, and it is made while the mesh is checked)."""
    yield (header.encode("ascii", "replace")[:80].ljust(80, b" ")
           + np.uint32(len(mesh.faces)).tobytes())
    for part, _, tri in mesh.corner_chunks():
        rec = np.zeros(len(tri), dtype=_STL_RECORD)
        rec["n"] = areas_normals(tri)[1] if normals is None else normals[part]
        # the float32 positions are the mesh's own (Mesh.vertices are float32 values)
        rec["v"] = tri
        yield rec.tobytes()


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
