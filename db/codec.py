"""Encodings between numpy arrays / Python values and the BLOB and JSON columns.

Every BLOB is little-endian and written by exactly one function here:

- per-face segment ids and ground-truth part indices: ``int32``, one per face;
- per-face SDF: ``float64``, one per face, metres;
- a transform ``T_to_from``: 16 ``float64`` in row-major order (128 bytes);
- joint values: ``float64`` vector; contacts: ``float64`` ``(k, 6)`` rows of
  point xyz then unit normal xyz;
- meshes: binary little-endian PLY with ``double`` vertices and ``int``
  indices, written and read by ``planner.mesh_io`` (exact round trip).

Tolerances used when validating decoded values are gathered in ``TOL``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Tolerances:
    """Numeric tolerances of the store's validation.

    ``rigid``: max abs deviation of ``R^T R`` from identity, of ``det R`` from 1
    and of the last row from ``0 0 0 1`` for a transform to count as rigid.
    ``extent``: max abs difference (metres) between stored and recomputed extents.
    """

    rigid: float = 1e-6
    extent: float = 1e-9


TOL = Tolerances()

_I32 = np.dtype("<i4")
_F64 = np.dtype("<f8")


def int32_to_blob(a: np.ndarray) -> bytes:
    """Encode an integer array ``(n,)`` as ``n`` little-endian int32 (range-checked)."""
    a = np.asarray(a)
    if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"expected a 1-D integer array, got shape {a.shape} dtype {a.dtype}")
    if a.size and (a.min() < np.iinfo(np.int32).min or a.max() > np.iinfo(np.int32).max):
        raise ValueError("values do not fit in int32")
    return a.astype(_I32, copy=False).tobytes()


def blob_to_int32(b: bytes) -> np.ndarray:
    """Decode an int32 BLOB to a read-only ``(n,)`` int32 array."""
    if len(b) % _I32.itemsize:
        raise ValueError(f"int32 BLOB of {len(b)} bytes is not a multiple of 4")
    return np.frombuffer(b, dtype=_I32).astype(np.int32, copy=False)


def float64_to_blob(a: np.ndarray, shape_tail: tuple[int, ...] = ()) -> bytes:
    """Encode a float array of shape ``(n, *shape_tail)`` as little-endian float64."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (n, {shape_tail}), got {a.shape}")
    return a.astype(_F64, copy=False).tobytes()


def blob_to_float64(b: bytes, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    """Decode a float64 BLOB to a read-only array of shape ``(n, *shape_tail)``."""
    row = _F64.itemsize * int(np.prod(shape_tail, dtype=np.int64))
    if len(b) % row:
        raise ValueError(f"float64 BLOB of {len(b)} bytes is not a multiple of {row}")
    return np.frombuffer(b, dtype=_F64).astype(np.float64, copy=False).reshape(-1, *shape_tail)


def transform_to_blob(T: np.ndarray) -> bytes:
    """Encode a ``(4, 4)`` float64 transform as 16 row-major float64 (128 bytes)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"transform must be (4, 4), got {T.shape}")
    return T.astype(_F64, copy=False).tobytes(order="C")


def blob_to_transform(b: bytes) -> np.ndarray:
    """Decode a 128-byte BLOB to a read-only ``(4, 4)`` float64 transform."""
    if len(b) != 128:
        raise ValueError(f"transform BLOB must be 128 bytes, got {len(b)}")
    return np.frombuffer(b, dtype=_F64).astype(np.float64, copy=False).reshape(4, 4)


def rigid_error(T: np.ndarray) -> np.ndarray:
    """Deviation of transforms from a proper rigid motion.

    ``T``: ``(..., 4, 4)`` float. Returns ``(...)`` float64: the max of
    ``|R^T R - I|``, ``|det R - 1|`` and ``|last row - (0 0 0 1)|``; ``inf``
    where any entry is not finite.
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    eye = np.eye(3)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2))
    det = np.abs(np.linalg.det(R) - 1.0)
    last = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
    err = np.maximum(np.maximum(ortho, det), last)
    return np.where(np.isfinite(T).all(axis=(-1, -2)), err, np.inf)


def is_rigid(T: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` -> ``(...)`` bool: rigid within ``TOL.rigid``."""
    return rigid_error(T) <= TOL.rigid


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def to_json(value: Any) -> str:
    """Serialise ``value`` (numpy scalars and arrays allowed) to compact JSON text.

    NaN and infinity are refused: they are not JSON and SQLite's ``json_valid``
    would reject them.
    """
    return json.dumps(value, default=_json_default, allow_nan=False, separators=(",", ":"))


def from_json(text: str | None) -> Any:
    """Parse JSON text; ``None`` stays ``None``."""
    return None if text is None else json.loads(text)


def as_mapping(value: Any) -> dict[str, Any]:
    """Copy an optional mapping or dataclass (e.g. a params object) into a plain dict.

    ``None`` -> ``{}``.
    """
    if value is None:
        return {}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if not isinstance(value, Mapping):
        raise TypeError(f"expected a mapping or dataclass, got {type(value).__name__}")
    return dict(value)


def sha256_hex(data: bytes) -> str:
    """Hex sha256 of ``data`` (the key of the ``meshes`` table)."""
    return hashlib.sha256(data).hexdigest()
