"""PCL PCD v0.7 reader and writer: DATA ascii, binary and binary_compressed.

Our own, because Open3D's writer drops custom fields such as intensity, and because PCL's viewer
shows float64 positions as an empty cloud: we always write x, y, z as float32.

`binary_compressed` stores the fields one after the other (all x, then all y, ...) and compresses
that block with LZF, as PCL does: a header line, then uint32 compressed size, uint32 raw size and
the compressed bytes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import lzf
import numpy as np

from digitize.atomic import atomic_open
from digitize.errors import PcdError

DataMode = Literal["ascii", "binary", "binary_compressed"]

_TYPE_OF = {("F", 4): np.float32, ("F", 8): np.float64,
            ("I", 1): np.int8, ("I", 2): np.int16, ("I", 4): np.int32, ("I", 8): np.int64,
            ("U", 1): np.uint8, ("U", 2): np.uint16, ("U", 4): np.uint32, ("U", 8): np.uint64}
_CODE_OF = {np.dtype(v): k for k, v in _TYPE_OF.items()}
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                "POINTS", "DATA")
_MAX_HEADER_LINES = 64


@dataclass
class PointCloud:
    """A cloud as read from or written to PCD.

    points: (N, 3) float32 x, y, z. fields: extra per-point values by name, each (N,) or (N, K).
    viewpoint: PCL's VIEWPOINT (tx ty tz qw qx qy qz).
    """

    points: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)

    def __len__(self) -> int:
        return len(self.points)


def write_pcd(path: str | os.PathLike, points: np.ndarray, *,
              fields: dict[str, np.ndarray] | None = None, data: DataMode = "binary",
              viewpoint: tuple[float, ...] | None = None) -> None:
    """Write `points` (N, 3) as float32 x y z plus `fields` (each (N,) or (N, K)) to `path`.

    The file appears complete or not at all (temporary name, then rename).
    """
    columns = _columns(points, fields or {})
    n = len(points)
    if data not in ("ascii", "binary", "binary_compressed"):
        raise PcdError(f"{path}: unknown DATA mode {data!r}")
    vp = viewpoint if viewpoint is not None else PointCloud(points).viewpoint
    header = _header(columns, n, data, vp)
    with atomic_open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if data == "ascii":
            f.write(_ascii_body(columns, n))
        elif data == "binary":
            f.write(_records(columns, n).tobytes())
        else:
            raw = b"".join(np.ascontiguousarray(c).tobytes() for _, c in columns)
            # LZF can grow incompressible data by about 1/16; give it that room.
            packed = lzf.compress(raw, len(raw) + len(raw) // 16 + 64) if raw else b""
            f.write(np.array([len(packed), len(raw)], dtype="<u4").tobytes())
            f.write(packed)


def read_pcd(path: str | os.PathLike) -> PointCloud:
    """Read a PCD file (v0.5-0.7, any DATA mode). Raises PcdError naming what is wrong."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise PcdError(f"{path}: cannot read: {exc.strerror}") from exc
    header, offset = _parse_header(path, blob)
    names, dtypes, counts, n = header["names"], header["dtypes"], header["counts"], header["n"]
    body = blob[offset:]
    mode = header["data"]
    if mode == "ascii":
        columns = _parse_ascii(path, body, dtypes, counts, n)
    elif mode == "binary":
        pairs = enumerate(zip(dtypes, counts, strict=True))
        record = np.dtype([(f"f{i}", dt, (c,)) for i, (dt, c) in pairs])
        need = record.itemsize * n
        if len(body) < need:
            raise PcdError(f"{path}: truncated binary data: {len(body)} bytes for {n} points "
                           f"of {record.itemsize} bytes")
        rec = np.frombuffer(body[:need], dtype=record, count=n)
        columns = [rec[f"f{i}"] for i in range(len(names))]
    else:
        columns = _parse_compressed(path, body, dtypes, counts, n)
    by_name = {}
    for name, col, c in zip(names, columns, counts, strict=True):
        if name == "_":  # PCL's padding fields
            continue
        by_name[name] = col.reshape(n) if c == 1 else col.reshape(n, c)
    for axis in "xyz":
        if axis not in by_name:
            raise PcdError(f"{path}: FIELDS has no {axis!r}")
    points = np.stack([by_name.pop(a).astype(np.float32) for a in "xyz"], axis=1)
    return PointCloud(points=points, fields=by_name, viewpoint=header["viewpoint"])


def _columns(points: np.ndarray, fields: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise PcdError(f"points must be (N, 3), got {points.shape}")
    n = len(points)
    columns = [(a, np.ascontiguousarray(points[:, i], dtype=np.float32)) for i, a in
               enumerate("xyz")]
    for name, values in fields.items():
        values = np.asarray(values)
        if not name.isidentifier() or name in "xyz":
            raise PcdError(f"field name {name!r} is not allowed")
        if values.dtype == np.float64:
            values = values.astype(np.float32)
        if values.dtype == np.bool_:
            values = values.astype(np.uint8)
        if values.dtype not in _CODE_OF:
            raise PcdError(f"field {name!r}: dtype {values.dtype} has no PCD type")
        if values.shape[0] != n or values.ndim not in (1, 2):
            raise PcdError(f"field {name!r}: shape {values.shape} does not match {n} points")
        columns.append((name, values))
    return columns


def _header(columns, n: int, data: str, viewpoint) -> str:
    codes = [_CODE_OF[c.dtype] for _, c in columns]
    counts = [1 if c.ndim == 1 else c.shape[1] for _, c in columns]
    return "\n".join([
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(name for name, _ in columns),
        "SIZE " + " ".join(str(size) for _, size in codes),
        "TYPE " + " ".join(t for t, _ in codes),
        "COUNT " + " ".join(map(str, counts)),
        f"WIDTH {n}",
        "HEIGHT 1",
        "VIEWPOINT " + " ".join(f"{v:.9g}" for v in viewpoint),
        f"POINTS {n}",
        f"DATA {data}",
        "",
    ])


def _records(columns, n: int) -> np.ndarray:
    record = np.dtype([(name, c.dtype, c.shape[1:]) for name, c in columns])
    rec = np.empty(n, dtype=record)
    for name, c in columns:
        rec[name] = c
    return rec


def _ascii_body(columns, n: int) -> bytes:
    if n == 0:
        return b""
    parts, fmts = [], []
    for _, c in columns:
        c2 = c.reshape(n, -1)
        parts.append(c2.astype(np.float64) if c.dtype.kind == "f" else c2)
        fmts += ["%.9g" if c.dtype.kind == "f" else "%d"] * c2.shape[1]
    table = np.concatenate([p.astype(object) for p in parts], axis=1)
    line = " ".join(fmts)
    return ("\n".join(line % tuple(row) for row in table) + "\n").encode("ascii")


def _parse_header(path: Path, blob: bytes) -> tuple[dict, int]:
    values: dict[str, list[str]] = {}
    offset = 0
    for _ in range(_MAX_HEADER_LINES):
        end = blob.find(b"\n", offset)
        if end < 0:
            raise PcdError(f"{path}: header ends before DATA")
        raw = blob[offset:end]
        offset = end + 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise PcdError(f"{path}: header is not ASCII text (not a PCD file?)") from None
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        if key not in _HEADER_KEYS:
            raise PcdError(f"{path}: unknown header line {line[:40]!r}")
        values[key] = rest
        if key == "DATA":
            break
    else:
        raise PcdError(f"{path}: no DATA line in the first {_MAX_HEADER_LINES} lines")
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in values:
            raise PcdError(f"{path}: header has no {key} line")
    names = values["FIELDS"]
    k = len(names)
    counts_raw = values.get("COUNT", ["1"] * k)
    for key, got in (("SIZE", values["SIZE"]), ("TYPE", values["TYPE"]), ("COUNT", counts_raw)):
        if len(got) != k:
            raise PcdError(f"{path}: {key} has {len(got)} entries for {k} FIELDS")
    try:
        sizes = [int(s) for s in values["SIZE"]]
        counts = [int(c) for c in counts_raw]
        width, height = int(values["WIDTH"][0]), int(values["HEIGHT"][0])
        n = int(values["POINTS"][0]) if "POINTS" in values else width * height
        viewpoint = tuple(float(v) for v in values.get("VIEWPOINT", [0, 0, 0, 1, 0, 0, 0]))
    except (ValueError, IndexError):
        raise PcdError(f"{path}: SIZE, COUNT, WIDTH, HEIGHT, POINTS and VIEWPOINT must be "
                       "numbers") from None
    dtypes = []
    for t, s in zip(values["TYPE"], sizes, strict=True):
        if (t, s) not in _TYPE_OF:
            raise PcdError(f"{path}: TYPE {t} with SIZE {s} is not a PCD type")
        dtypes.append(np.dtype(_TYPE_OF[(t, s)]).newbyteorder("<"))
    if min(counts, default=1) < 1 or width < 0 or height < 0:
        raise PcdError(f"{path}: COUNT, WIDTH and HEIGHT must be positive")
    if n != width * height:
        raise PcdError(f"{path}: POINTS {n} is not WIDTH*HEIGHT = {width * height}")
    data = values["DATA"][0] if values["DATA"] else ""
    if data not in ("ascii", "binary", "binary_compressed"):
        raise PcdError(f"{path}: unknown DATA mode {data!r}")
    return {"names": names, "dtypes": dtypes, "counts": counts, "n": n, "data": data,
            "viewpoint": viewpoint}, offset


def _parse_ascii(path: Path, body: bytes, dtypes, counts, n: int) -> list[np.ndarray]:
    lines = [ln for ln in body.decode("ascii", errors="replace").splitlines() if ln.strip()]
    if len(lines) < n:
        raise PcdError(f"{path}: truncated ascii data: {len(lines)} lines for {n} points")
    width = sum(counts)
    rows = [ln.split() for ln in lines[:n]]
    for i, row in enumerate(rows):
        if len(row) != width:
            raise PcdError(f"{path}: ascii point {i} has {len(row)} values, expected {width}")
    try:
        table = np.array(rows, dtype=np.float64).reshape(n, width)
    except ValueError:
        raise PcdError(f"{path}: ascii data holds a value that is not a number") from None
    columns, start = [], 0
    for dt, c in zip(dtypes, counts, strict=True):
        columns.append(table[:, start:start + c].astype(dt))
        start += c
    return columns


def _parse_compressed(path: Path, body: bytes, dtypes, counts, n: int) -> list[np.ndarray]:
    if len(body) < 8:
        raise PcdError(f"{path}: truncated binary_compressed data: no size fields")
    packed_size, raw_size = (int(v) for v in np.frombuffer(body[:8], dtype="<u4"))
    need = sum(dt.itemsize * c for dt, c in zip(dtypes, counts, strict=True)) * n
    if raw_size != need:
        raise PcdError(f"{path}: binary_compressed holds {raw_size} bytes, {n} points need {need}")
    if len(body) < 8 + packed_size:
        raise PcdError(f"{path}: truncated binary_compressed data: {len(body) - 8} of "
                       f"{packed_size} bytes")
    try:
        raw = lzf.decompress(body[8:8 + packed_size], raw_size) if raw_size else b""
    except ValueError:
        raw = None
    if raw is None or len(raw) != raw_size:
        raise PcdError(f"{path}: binary_compressed data does not decompress to {raw_size} bytes")
    columns, start = [], 0
    for dt, c in zip(dtypes, counts, strict=True):
        size = dt.itemsize * c * n
        columns.append(np.frombuffer(raw[start:start + size], dtype=dt).reshape(n, c))
        start += size
    return columns
