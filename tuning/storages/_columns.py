"""Columns of per-run metrics, packed: what a trial's `runs` (and a race block's) hold on storage.

A column-oriented table of Python values (`{name: [value, …]}`, as `DataFrame.to_dict("list")`
gives) becomes one small JSON object:

    {"codec": "gw-columns-1", "rows": n,
     "columns": [[name, kind, extra], …],  # in the table's order
     "data": base64 of zlib of every column's bytes, one after the other}

with one `kind` per column: `f8` floats (IEEE-754 float64), `i8` ints (int64), `b1` bools (one
byte each), all little-endian and byte-shuffled (byte 0 of every value, then byte 1, …: the
exponents and high bytes of similar numbers compress); `cat` strings (`extra` the distinct
values in order of first appearance, the data their indices as u1/u2/i4); and `json` for any
other column (`extra` the values themselves, no bytes). Unpacking gives back the same Python
values of the same types (bit for bit: NaN, -0.0), so a table read back is the one written.

The floats are what takes the room: 1,260 float64 of measured metrics per trial of the final
study do not compress much (≈ 7 KB of its ≈ 10 KB), but they are a third of their JSON text.
"""

from __future__ import annotations

import base64
import zlib
from typing import Any

import numpy as np

CODEC = "gw-columns-1"
_LEVEL = 6  # zlib: 9 saves < 1 % here, at twice the time
_NUMERIC = {"f8": "<f8", "i8": "<i8", "b1": "u1"}
_INT64 = (-(2 ** 63), 2 ** 63 - 1)


def is_packed(value: Any) -> bool:
    """A packed table (else: columns as JSON lists, as gw-tune stored them before)."""
    return isinstance(value, dict) and value.get("codec") == CODEC


def pack(columns: dict[str, list[Any]]) -> dict[str, Any]:
    """`columns` (equal lengths) as a packed table; an already packed one is returned as is."""
    if is_packed(columns):
        return columns
    lengths = {len(values) for values in columns.values()}
    if len(lengths) > 1:
        raise ValueError(f"columns of unequal lengths: {sorted(lengths)}")
    rows = lengths.pop() if lengths else 0
    header: list[list[Any]] = []
    chunks: list[bytes] = []
    for name, values in columns.items():
        kind = _kind(values)
        if kind == "cat":
            distinct = list(dict.fromkeys(values))
            index = {v: i for i, v in enumerate(distinct)}
            code = "u1" if len(distinct) <= 256 else "<u2" if len(distinct) <= 65536 else "<i4"
            chunks.append(np.array([index[v] for v in values], dtype=code).tobytes())
            header.append([str(name), kind, distinct])
        elif kind == "json":
            header.append([str(name), kind, list(values)])
        else:
            chunks.append(_shuffle(np.array(values, dtype=_NUMERIC[kind])))
            header.append([str(name), kind])
    data = base64.b64encode(zlib.compress(b"".join(chunks), _LEVEL)).decode("ascii")
    return {"codec": CODEC, "rows": rows, "columns": header, "data": data}


def unpack(value: dict[str, Any]) -> dict[str, list[Any]]:
    """The columns of a packed table, as Python lists; columns as JSON lists pass unchanged."""
    if not is_packed(value):
        return value
    return decode(value, base64.b64decode(value["data"]))


def decode(value: dict[str, Any], data: bytes) -> dict[str, list[Any]]:
    """The columns of a packed table's header (`rows`, `columns`) and its compressed bytes."""
    rows = int(value["rows"])
    raw = zlib.decompress(data)
    out: dict[str, list[Any]] = {}
    at = 0
    for entry in value["columns"]:
        name, kind = entry[0], entry[1]
        if kind == "json":
            out[name] = list(entry[2])
            continue
        if kind == "cat":
            distinct = entry[2]
            code = np.dtype("u1" if len(distinct) <= 256 else
                            "<u2" if len(distinct) <= 65536 else "<i4")
            size = rows * code.itemsize
            indices = np.frombuffer(raw, dtype=code, count=rows, offset=at)
            out[name] = [distinct[i] for i in indices.tolist()]
        else:
            dtype = np.dtype(_NUMERIC[kind])
            size = rows * dtype.itemsize
            array = _unshuffle(raw[at:at + size], dtype, rows)
            out[name] = array.astype(bool).tolist() if kind == "b1" else array.tolist()
        at += size
    if at != len(raw):
        raise ValueError(f"packed table: {len(raw) - at} bytes left over after its columns")
    return out


def _kind(values: list[Any]) -> str:
    """How a column is packed: one type throughout, else JSON as it is."""
    types = {type(v) for v in values}
    if types == {bool}:
        return "b1"
    if types == {float}:
        return "f8"
    if types == {int} and all(_INT64[0] <= v <= _INT64[1] for v in values):
        return "i8"
    if types == {str}:
        return "cat"
    return "json"  # empty, mixed (ints among floats keep their type), None, numpy scalars


def _shuffle(array: np.ndarray) -> bytes:
    if array.dtype.itemsize == 1:
        return array.tobytes()
    return np.frombuffer(array.tobytes(), dtype="u1").reshape(-1, array.dtype.itemsize).T.tobytes()


def _unshuffle(data: bytes, dtype: np.dtype, rows: int) -> np.ndarray:
    planes = np.frombuffer(data, dtype="u1").reshape(dtype.itemsize, rows)
    return np.frombuffer(planes.T.tobytes(), dtype=dtype)
