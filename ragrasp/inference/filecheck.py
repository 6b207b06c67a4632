"""Is a user's mesh / cloud file complete? Format-level checks before any parser sees it.

Why: parsers read a cut-off file silently (a PLY whose header promises more vertices than the body
holds gives a smaller cloud, a truncated binary STL parses to "no triangles", an XYZ cut mid-number
turns ``1.9385e-02`` into ``1.9385``, which then looks like a unit error). Each check compares what
the file's own header or format promises with what it holds, so the error can say *truncated* and
by how much. Text formats have no length header; there the rule is that the last line must end
with a newline (every common writer ends each line with one; a file cut mid-write does not).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.inference.errors import InputError

__all__ = ["PlyHeader", "check_complete", "read_pcd_header", "read_ply_header"]

_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}  # fmt: skip


@dataclass(frozen=True)
class PlyHeader:
    """What a PLY header promises: format, element counts, and the minimum body size in bytes."""

    format: str  # "ascii" | "binary_little_endian" | "binary_big_endian"
    counts: dict[str, int]
    header_bytes: int
    min_body_bytes: int  # binary only: exact for fixed-size elements, a lower bound with list properties

    @property
    def n_vertices(self) -> int:
        return self.counts.get("vertex", 0)

    @property
    def n_faces(self) -> int:
        return self.counts.get("face", 0)


def _truncated(path: Path, what: str) -> InputError:
    return InputError(f"{path}: truncated or corrupt file ({what}); expected a complete file (re-export or re-copy it)")


def read_ply_header(path: Path) -> PlyHeader:
    """Parse a PLY header (ASCII lines up to ``end_header``) without reading the body."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head.startswith(b"ply"):
        raise _truncated(path, "no 'ply' magic line")
    end = head.find(b"end_header")
    if end < 0:
        raise _truncated(path, "no 'end_header' line")
    nl = head.find(b"\n", end)
    header_bytes = (nl + 1) if nl >= 0 else len(head)
    fmt, counts, min_body, current = "", {}, 0, None
    for raw in head[:end].decode("ascii", "replace").splitlines():
        tok = raw.split()
        if not tok:
            continue
        try:
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                current = tok[1]
                counts[current] = int(tok[2])
            elif tok[0] == "property" and current is not None:
                n = counts[current]
                if tok[1] == "list":  # count type, index type, name: at least a triangle per element
                    min_body += n * (_PLY_SIZES[tok[2]] + (3 if current == "face" else 0) * _PLY_SIZES[tok[3]])
                else:
                    min_body += n * _PLY_SIZES[tok[1]]
        except (IndexError, KeyError, ValueError):
            raise _truncated(path, f"unreadable PLY header line {raw.strip()!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _truncated(path, f"PLY format {fmt!r}; expected ascii or binary_little/big_endian")
    return PlyHeader(fmt, counts, header_bytes, min_body)


def _check_ply(path: Path) -> None:
    h = read_ply_header(path)
    size = path.stat().st_size
    if h.format != "ascii":
        body = size - h.header_bytes
        if body < h.min_body_bytes:
            promised = ", ".join(f"{n} {k}" for k, n in h.counts.items())
            raise _truncated(path, f"the header promises {promised} (at least {h.min_body_bytes} bytes), the body "
                                   f"holds {body} bytes")  # fmt: skip
        return
    with open(path, "rb") as fh:
        fh.seek(h.header_bytes)
        body = fh.read()
    lines = [ln for ln in body.split(b"\n") if ln.strip()]
    need = sum(h.counts.values())
    if len(lines) < need:
        raise _truncated(path, f"the header promises {need} element lines "
                               f"({', '.join(f'{n} {k}' for k, n in h.counts.items())}), the body holds {len(lines)}")  # fmt: skip
    _check_text_end(path, body)


def _check_text_end(path: Path, body: bytes) -> None:
    if body and not body.endswith((b"\n", b"\r")):
        last = body.rsplit(b"\n", 1)[-1].decode("ascii", "replace").strip()
        raise _truncated(path, f"the last line {last[:40]!r} has no line end, so the file may be cut mid-number; "
                               "if the file is complete, add a final newline")  # fmt: skip


def _check_stl(path: Path) -> None:
    """Binary STL: 84-byte header (its 80-byte comment may start with "solid", too) + 50 bytes per
    triangle as counted in the header; ASCII STL (text that starts with "solid"): closed by "endsolid"."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(1024)
        fh.seek(max(0, size - 1024))
        tail = fh.read()
    n = struct.unpack("<I", head[80:84])[0] if len(head) >= 84 else None
    if n is not None and size == 84 + 50 * n:
        return
    if head.lstrip().startswith(b"solid") and b"\0" not in head and b"facet" in head:
        if b"endsolid" not in tail:
            raise _truncated(path, "ASCII STL without its closing 'endsolid' line")
        return
    if n is None:
        raise _truncated(path, f"{size} bytes, shorter than the 84-byte binary STL header")
    if size < 84 + 50 * n:
        raise _truncated(path, f"the binary STL header promises {n} triangles ({84 + 50 * n} bytes), the file has "
                               f"{size} bytes")  # fmt: skip


def _check_glb(path: Path) -> None:
    with open(path, "rb") as fh:
        head = fh.read(12)
    if len(head) < 12 or head[:4] != b"glTF":
        raise _truncated(path, "no GLB header ('glTF' magic, version, length)")
    length = struct.unpack("<I", head[8:12])[0]
    size = path.stat().st_size
    if size < length:
        raise _truncated(path, f"the GLB header promises {length} bytes, the file has {size}")


def _check_npy(path: Path) -> None:
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            shape, fortran, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                                     else np.lib.format.read_array_header_2_0(fh))  # fmt: skip
            offset = fh.tell()
    except ValueError as exc:
        raise _truncated(path, f"not a NumPy .npy file: {exc}") from None
    if dtype.hasobject:
        raise InputError(f"{path}: .npy of Python objects; expected a float array of shape (N, 3)")
    need = int(np.prod(shape)) * dtype.itemsize
    have = path.stat().st_size - offset
    if have < need:
        raise _truncated(path, f"the .npy header promises shape {shape} {dtype} ({need} bytes), the file holds {have}")


def read_pcd_header(path: Path, raw: bytes) -> tuple[dict[str, list[str]], int]:
    """(header fields by upper-case key, offset of the body) of a PCD file's bytes, up to its DATA line;
    a header cut before that line is named as truncated."""
    header, pos = {}, 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        if end < 0:
            break
        line = raw[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            return header, pos
    raise _truncated(path, "the PCD header ends before its DATA line")


def _check_pcd(path: Path) -> None:
    raw = path.read_bytes()
    header, pos = read_pcd_header(path, raw)
    try:
        n = int(header.get("POINTS", header.get("WIDTH", ["0"]))[0])
        sizes = [int(s) for s in header.get("SIZE", [])]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(sizes))]
    except ValueError:
        raise _truncated(path, "unreadable PCD header numbers (POINTS / SIZE / COUNT)") from None
    kind = header.get("DATA", ["ascii"])[0].lower()
    body = raw[pos:]
    if kind == "binary":
        need = n * sum(s * c for s, c in zip(sizes, counts))
        if len(body) < need:
            raise _truncated(path, f"the PCD header promises {n} points ({need} bytes), the body holds {len(body)}")
    elif kind == "ascii":
        rows = sum(1 for ln in body.split(b"\n") if ln.strip())
        if rows < n:
            raise _truncated(path, f"the PCD header promises {n} points, the body holds {rows} lines")
        _check_text_end(path, body)


def _check_obj(path: Path) -> None:
    """OBJ: the object library's loader refuses files cut mid-record whose mesh is not closed; with
    open surfaces accepted here, an unterminated last record is refused the same way as a cloud's."""
    with open(path, "rb") as fh:
        fh.seek(max(0, path.stat().st_size - 256))
        tail = fh.read()
    _check_text_end(path, tail)


def check_complete(path: str | Path) -> None:
    """Raise InputError naming the file as truncated / corrupt when its format says it is incomplete."""
    path = Path(path)
    suffix = path.suffix.lower()
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file (0 bytes); expected a mesh or a point cloud")
    check = {".ply": _check_ply, ".stl": _check_stl, ".glb": _check_glb, ".npy": _check_npy, ".pcd": _check_pcd,
             ".obj": _check_obj, ".off": _check_obj, ".xyz": lambda p: _check_text_end(p, _tail(p)),
             ".txt": lambda p: _check_text_end(p, _tail(p))}.get(suffix)  # fmt: skip
    if check is not None:
        check(path)


def _tail(path: Path, n: int = 256) -> bytes:
    with open(path, "rb") as fh:
        fh.seek(max(0, path.stat().st_size - n))
        return fh.read()
