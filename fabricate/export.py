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
from pathlib import Path

import lib3mf
import numpy as np

from .errors import FabricateError
from .mesh import Mesh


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


def stl_bytes(mesh: Mesh, header: str = "fabricate") -> bytes:
    """Binary STL of ``mesh`` in millimetres (float32 positions, unit facet normals)."""
    tri = mesh.triangles.astype(np.float32)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).astype(np.float64)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"] = n
    rec["v"] = tri
    head = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    return head + np.uint32(len(tri)).tobytes() + rec.tobytes()


def threemf_bytes(mesh: Mesh, title: str, metadata: dict[str, str]) -> bytes:
    """A 3MF package with one mesh object, unit millimetre, and ``metadata`` in the model.

    Written by lib3mf, the 3MF Consortium's reference implementation, so that its
    strict reader accepts it.
    """
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.SetUnit(lib3mf.ModelUnit.MilliMeter)
    obj = model.AddMeshObject()
    obj.SetName(title)
    verts = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
    # Hand lib3mf the numpy buffers directly: its Python wrapper would build one
    # ctypes object per vertex and triangle.
    vbuf = (lib3mf.Position * len(verts)).from_buffer(verts)
    fbuf = (lib3mf.Triangle * len(faces)).from_buffer(faces)
    wrapper.checkError(obj, wrapper.lib.lib3mf_meshobject_setgeometry(
        obj._handle, ctypes.c_uint64(len(verts)), vbuf, ctypes.c_uint64(len(faces)), fbuf))
    if not obj.IsManifoldAndOriented():
        raise FabricateError("internal: lib3mf finds the mesh not manifold and oriented")
    group = model.GetMetaDataGroup()
    group.AddMetaData("", "Title", title, "string", False)
    for key, value in metadata.items():
        # Names outside the core's well-known set must live in a namespace of ours.
        ns = "" if key in _CORE_METADATA else METADATA_NAMESPACE
        group.AddMetaData(ns, key, value, "string", False)
    # lib3mf would draw random UUIDs: derive them from the content so that the same
    # spec gives a byte-identical file.
    digest = hashlib.sha256(verts.tobytes() + faces.tobytes()).hexdigest()
    ident = lambda kind: str(uuid.uuid5(uuid.NAMESPACE_URL, f"fabricate:{digest}:{kind}"))  # noqa: E731
    obj.SetUUID(ident("object"))
    item = model.AddBuildItem(obj, wrapper.GetIdentityTransform())
    item.SetUUID(ident("item"))
    model.SetBuildUUID(ident("build"))
    writer = model.QueryWriter("3mf")
    lib = wrapper.lib
    needed = ctypes.c_uint64(0)
    empty = (ctypes.c_uint8 * 0)()
    wrapper.checkError(writer, lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(0), needed, empty))
    buf = (ctypes.c_uint8 * needed.value)()
    wrapper.checkError(writer, lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(needed.value), needed, buf))
    return bytes(buf)


METADATA_NAMESPACE = "urn:fabricate:3mf:metadata"
_CORE_METADATA = {"Title", "Designer", "Description", "Copyright", "LicenseTerms", "Rating",
                  "CreationDate", "ModificationDate", "Application"}
