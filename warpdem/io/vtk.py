"""VTK XML PolyData (``.vtp``) frames and their ``.pvd`` time index, with NumPy only.

ParaView (and VisIt) open the ``.pvd`` as a time series. Each ``.vtp`` holds the sphere centres as
points with one vertex cell each (so they show without a filter; use the Glyph filter with
scale array ``radius``, factor 2, for spheres) and point arrays: ``radius`` [m], ``body`` (clump
index), ``template`` (clump template index), ``velocity`` [m/s] (of the sphere centre:
v + omega x r). This is what LIGGGHTS/Yade users expect from a DEM dump.

Data are written inline, base64 (``format="binary"``: a UInt32 byte count followed by the raw
little-endian values, encoded together, as VTK's XML readers want for uncompressed data) or as
text (``encoding="ascii"``). Every file is written to a temporary name and renamed.
"""

from __future__ import annotations

import base64
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from warpdem.errors import InputError
from warpdem.io.records import write_atomically as write_text_atomically

__all__ = ["write_vtp", "write_pvd", "write_frames_vtk", "read_vtp", "read_pvd", "write_text_atomically"]

_VTK_TYPES = {
    np.dtype(np.float32): "Float32",
    np.dtype(np.float64): "Float64",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint8): "UInt8",
}
_NP_TYPES = {v: k for k, v in _VTK_TYPES.items()}


def _data_array(name: str | None, a: np.ndarray, encoding: str) -> str:
    a = np.ascontiguousarray(a)
    if a.dtype not in _VTK_TYPES:
        a = a.astype(np.float32 if a.dtype.kind == "f" else np.int64)
    comps = 1 if a.ndim == 1 else a.shape[1]
    head = f'<DataArray type="{_VTK_TYPES[a.dtype]}"' + (f' Name="{name}"' if name else "")
    head += f' NumberOfComponents="{comps}" format="{encoding}">'
    if encoding == "binary":
        raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        body = base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode("ascii")
    else:
        fmt = "%.9g" if a.dtype.kind == "f" else "%d"
        body = " ".join(fmt % x for x in a.ravel())
    return f"{head}{body}</DataArray>\n"


def write_vtp(path, points, point_data: dict | None = None, *, encoding: str = "binary") -> Path:
    """Write ``points`` (N, 3) with one vertex cell each and ``point_data`` arrays ((N,) or (N, k))."""
    if encoding not in ("binary", "ascii"):
        raise ValueError(f"encoding = {encoding!r}: must be 'binary' or 'ascii'")
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    n = len(pts)
    arrays = []
    for name, a in (point_data or {}).items():
        a = np.asarray(a)
        if a.shape[0] != n:
            raise ValueError(f"point array {name!r} has {a.shape[0]} rows for {n} points")
        arrays.append(_data_array(name, a, encoding))
    scalars = next(iter(point_data or {}), "")
    out = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt32">\n',
        "<PolyData>\n",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" '
        'NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="0">\n',
        f'<PointData Scalars="{scalars}">\n',
        *arrays,
        "</PointData>\n<Points>\n",
        _data_array("Points", pts, encoding),
        "</Points>\n<Verts>\n",
        _data_array("connectivity", np.arange(n, dtype=np.int64), encoding),
        _data_array("offsets", np.arange(1, n + 1, dtype=np.int64), encoding),
        "</Verts>\n</Piece>\n</PolyData>\n</VTKFile>\n",
    ]
    return write_text_atomically(path, "".join(out))


def write_pvd(path, entries) -> Path:
    """Write a ParaView collection: ``entries`` = [(time [s], file relative to the .pvd), ...]."""
    rows = "".join(f'<DataSet timestep="{float(t):.9g}" group="" part="0" file="{f}"/>\n' for t, f in entries)
    text = (
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        f"<Collection>\n{rows}</Collection>\n</VTKFile>\n"
    )
    return write_text_atomically(path, text)


def write_frames_vtk(folder, frames: dict, *, name: str = "particles", encoding: str = "binary") -> Path:
    """One ``.vtp`` per frame of ``frames`` (the arrays of :mod:`warpdem.io.frames`) in ``folder``
    plus ``folder/<name>.pvd``; returns the .pvd path."""
    folder = Path(folder)
    sb = np.asarray(frames["sphere_body"], dtype=np.int64)
    radius = np.asarray(frames["sphere_radius"], dtype=np.float32)
    tpl = np.asarray(frames["body_template"], dtype=np.int32)[sb] if "body_template" in frames else None
    entries = []
    for f, t in enumerate(np.asarray(frames["time"])):
        x = np.asarray(frames["sphere_pos"][f], dtype=np.float64)
        v = frames["body_vel"][f][sb] + np.cross(frames["body_omega"][f][sb], x - frames["body_pos"][f][sb])
        data = {"radius": radius, "body": sb.astype(np.int32), "velocity": v.astype(np.float32)}
        if tpl is not None:
            data["template"] = tpl
        file = f"{name}_{f:06d}.vtp"
        write_vtp(folder / file, x, data, encoding=encoding)
        entries.append((float(t), file))
    return write_pvd(folder / f"{name}.pvd", entries)


def _decode(da: ET.Element, header: np.dtype) -> np.ndarray:
    dtype = _NP_TYPES[da.get("type")]
    comps = int(da.get("NumberOfComponents", "1"))
    text = (da.text or "").strip()
    if da.get("format") == "binary":
        raw = base64.b64decode(text)
        nbytes = int(np.frombuffer(raw[: header.itemsize], dtype=header)[0])
        a = np.frombuffer(raw[header.itemsize : header.itemsize + nbytes], dtype=dtype.newbyteorder("<"))
    else:
        a = np.array(text.split(), dtype=dtype) if text else np.zeros(0, dtype)
    return a.reshape(-1, comps) if comps > 1 else a


def read_vtp(path) -> dict[str, np.ndarray]:
    """Points and point arrays of a ``.vtp`` written by :func:`write_vtp` ("Points" + each name)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"{path}: not a readable VTK XML file ({exc})") from None
    header = np.dtype(np.uint64 if root.get("header_type") == "UInt64" else np.uint32)
    piece = root.find("PolyData/Piece")
    if piece is None:
        raise InputError(f"{path}: no PolyData/Piece element")
    out = {"Points": _decode(piece.find("Points/DataArray"), header)}
    for da in piece.findall("PointData/DataArray"):
        out[da.get("Name")] = _decode(da, header)
    return out


def read_pvd(path) -> list[tuple[float, Path]]:
    """(time, file path) of each data set of a ``.pvd`` collection."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"{path}: not a readable .pvd file ({exc})") from None
    return [(float(d.get("timestep")), path.parent / d.get("file")) for d in root.iter("DataSet")]
