"""Writers: binary STL and 3MF (core spec, via lib3mf), each written atomically.

A file appears under its final name only complete: bytes go to a temporary
file in the same folder, are flushed to disk, then renamed over the target.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import uuid
import tempfile
from collections.abc import Sequence
from pathlib import Path

import lib3mf
import numpy as np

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
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def stl_bytes(mesh: Mesh, header: str = "fabricate") -> bytearray:
    """Binary STL of ``mesh`` in millimetres (float32 positions, unit facet normals)."""
    f = len(mesh.faces)
    data = bytearray(84 + 50 * f)
    data[:80] = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    data[80:84] = np.uint32(f).tobytes()
    # the records are filled in place, a chunk of faces at a time: the whole file
    # is then the only large thing this makes
    rec = np.frombuffer(data, dtype=_STL_RECORD, offset=84)
    # the float32 positions are the mesh's own (Mesh.vertices are float32 values)
    verts = mesh.vertices.astype(np.float32)
    for part, faces, tri in mesh.corner_chunks():
        rec["n"][part] = areas_normals(tri)[1]
        rec["v"][part] = np.take(verts, faces, axis=0)
    return data


_STL_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def threemf_bytes(mesh: Mesh, title: str, metadata: dict[str, str],
                  colors: np.ndarray | None = None,
                  palette: Sequence[tuple[int, int, int]] = (),
                  thumbnail: bytes | None = None) -> bytearray:
    """A 3MF package with one mesh object, unit millimetre, and ``metadata`` in the model.

    ``colors`` (f,) int64 indexes ``palette`` per triangle (core-spec base materials
    with display colours); ``thumbnail`` is a PNG stored as the package thumbnail.
    Written by lib3mf, the 3MF Consortium's reference implementation, so that its
    strict reader accepts it.
    """
    return _package([mesh], [colors], palette, title, metadata, thumbnail, combine=False)


def threemf_parts_bytes(parts: Sequence[Mesh], part_colors: Sequence[int],
                        palette: Sequence[tuple[int, int, int]], title: str,
                        metadata: dict[str, str], thumbnail: bytes | None = None) -> bytearray:
    """A 3MF whose one object is made of ``parts``, one closed mesh per colour.

    Each part is its own mesh object with its colour; a components object holds
    them all and is the single build item, so a multi-material slicer sees one
    object with one volume per filament.
    """
    cols = [np.full(len(m.faces), c, dtype=np.int64) for m, c in zip(parts, part_colors)]
    return _package(list(parts), cols, palette, title, metadata, thumbnail, combine=True)


def _package(meshes: Sequence[Mesh], colors: Sequence[np.ndarray | None],
             palette: Sequence[tuple[int, int, int]], title: str, metadata: dict[str, str],
             thumbnail: bytes | None, combine: bool) -> bytearray:
    wrapper = lib3mf.get_wrapper()
    lib = wrapper.lib
    model = wrapper.CreateModel()
    model.SetUnit(lib3mf.ModelUnit.MilliMeter)
    digest = hashlib.sha256()
    for m in meshes:  # the arrays' own buffers: copies of them were 0.1 s at 2M faces
        digest.update(np.ascontiguousarray(m.vertices))
        digest.update(np.ascontiguousarray(m.faces))
    digest.update(repr(palette).encode())
    # lib3mf would draw random UUIDs: derive them from the content so that the same
    # spec gives a byte-identical file.
    ident = lambda kind: str(uuid.uuid5(uuid.NAMESPACE_URL, f"fabricate:{digest.hexdigest()}:{kind}"))  # noqa: E731
    group = None
    prop_ids: list[int] = []
    if any(c is not None for c in colors) and palette:
        group = model.AddBaseMaterialGroup()
        for i, (r, g, b) in enumerate(palette):
            prop_ids.append(group.AddMaterial(f"color {i + 1}", wrapper.RGBAToColor(r, g, b, 255)))
    objects = []
    for k, (mesh, col) in enumerate(zip(meshes, colors)):
        obj = model.AddMeshObject()
        obj.SetName(title if len(meshes) == 1 else f"{title} part {k + 1}")
        verts = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
        # Hand lib3mf the numpy buffers directly: its Python wrapper would build one
        # ctypes object per vertex and triangle.
        vbuf = (lib3mf.Position * len(verts)).from_buffer(verts)
        fbuf = (lib3mf.Triangle * len(faces)).from_buffer(faces)
        wrapper.checkError(obj, lib.lib3mf_meshobject_setgeometry(
            obj._handle, ctypes.c_uint64(len(verts)), vbuf, ctypes.c_uint64(len(faces)), fbuf))
        if group is not None and col is not None:
            pid = np.asarray(prop_ids, dtype=np.uint32)[np.asarray(col) % len(prop_ids)]
            props = np.empty((len(faces), 4), dtype=np.uint32)
            props[:, 0] = group.GetResourceID()
            props[:, 1:] = pid[:, None]
            pbuf = (lib3mf.TriangleProperties * len(faces)).from_buffer(props)
            wrapper.checkError(obj, lib.lib3mf_meshobject_setalltriangleproperties(
                obj._handle, ctypes.c_uint64(len(faces)), pbuf))
            obj.SetObjectLevelProperty(group.GetResourceID(), int(pid[0]) if len(pid) else prop_ids[0])
            del pbuf, props, pid
        # lib3mf holds its own copies: ours would live through the write (flower n = 7:
        # 85 MB)
        del vbuf, fbuf, verts, faces
        obj.SetUUID(ident(f"object {k}"))
        objects.append(obj)
    meta = model.GetMetaDataGroup()
    meta.AddMetaData("", "Title", title, "string", False)
    for key, value in metadata.items():
        # Names outside the core's well-known set must live in a namespace of ours.
        ns = "" if key in _CORE_METADATA else METADATA_NAMESPACE
        meta.AddMetaData(ns, key, value, "string", False)
    identity = wrapper.GetIdentityTransform()
    if combine:
        whole = model.AddComponentsObject()
        whole.SetName(title)
        for obj in objects:
            whole.AddComponent(obj, identity)
        whole.SetUUID(ident("components"))
        items = [model.AddBuildItem(whole, identity)]
    else:
        items = [model.AddBuildItem(obj, identity) for obj in objects]
    for k, item in enumerate(items):
        item.SetUUID(ident(f"item {k}"))
    model.SetBuildUUID(ident("build"))
    if thumbnail:
        att = model.CreatePackageThumbnailAttachment()
        data = (ctypes.c_uint8 * len(thumbnail)).from_buffer_copy(thumbnail)
        wrapper.checkError(att, lib.lib3mf_attachment_readfrombuffer(
            att._handle, ctypes.c_uint64(len(thumbnail)), data))
    writer = model.QueryWriter("3mf")
    needed = ctypes.c_uint64(0)
    empty = (ctypes.c_uint8 * 0)()
    wrapper.checkError(writer, lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(0), needed, empty))
    # straight into the bytes returned (at 2M triangles the package is 37 MB, and
    # lib3mf's own copy lives until the writer goes)
    data = bytearray(needed.value)
    view = (ctypes.c_uint8 * len(data)).from_buffer(data)
    wrapper.checkError(writer, lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(len(data)), needed, view))
    del view
    return data


METADATA_NAMESPACE = "urn:fabricate:3mf:metadata"
_CORE_METADATA = {"Title", "Designer", "Description", "Copyright", "LicenseTerms", "Rating",
                  "CreationDate", "ModificationDate", "Application"}
