"""Explicit stage state as plain data: msgpack with numpy arrays, and the checks of a restore.

Every stage a service snapshots has ``state() -> dict`` (plain values: None, bool, int, float, str,
bytes, lists, dicts with str keys, and numpy arrays) and ``restore(state)`` on an object built alike
from the mission set-up. `pack` / `unpack` turn such a dict into bytes and back: an array is a msgpack
extension (code 1) holding ``[dtype, shape, bytes]`` with the dtype from `DTYPES` (bool arrays as
packed bits); anything else (an object array, a dtype not listed, bytes that do not fill the shape) is
a `StateError`. Nothing in it can run code: msgpack builds only plain values, and an array is built
from raw bytes of a listed dtype.

`restore` reads a state with the helpers below (`version`, `array`, `integer`, `number`, ...), which
raise `StateError` naming the field on a wrong type, dtype or shape: one line for the service to
report, never a traceback.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import msgpack
import numpy as np

__all__ = [
    "DTYPES", "StateError", "array", "boolean", "check_version", "integer", "mapping", "number",
    "opt_array", "opt_number", "pack", "sequence", "text", "unpack",
]

_ND = 1  # msgpack extension code of an array
# the dtypes an array in a state may have (little-endian, as numpy writes them on x86-64 and ARM)
DTYPES = frozenset({"|b1", "|u1", "|i1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f4", "<f8"})


class StateError(ValueError):
    """A stored state that this code cannot restore (wrong version, field, type, dtype or shape)."""


# -- bytes --------------------------------------------------------------------------------------
def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        a = obj.astype(obj.dtype.newbyteorder("<")) if obj.dtype.byteorder == ">" else obj
        if a.dtype.str not in DTYPES:
            raise StateError(f"an array of dtype {obj.dtype} cannot be stored in a state")
        data = np.packbits(a.ravel()).tobytes() if a.dtype == np.bool_ else np.ascontiguousarray(a).tobytes()
        return msgpack.ExtType(_ND, msgpack.packb([a.dtype.str, list(a.shape), data], use_bin_type=True))
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise StateError(f"a {type(obj).__name__} cannot be stored in a state")


def _ext(code: int, data: bytes) -> np.ndarray:
    if code != _ND:
        raise StateError(f"unknown msgpack extension {code} in a state")
    try:
        dtype, shape, raw = msgpack.unpackb(data, raw=False)
    except Exception:
        raise StateError("a damaged array in a state") from None
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise StateError(f"an array of dtype {dtype!r} (not one of {', '.join(sorted(DTYPES))})")
    if (not isinstance(shape, list) or len(shape) > 8
            or not all(type(n) is int and 0 <= n < 2**40 for n in shape) or not isinstance(raw, bytes)):
        raise StateError("an array with a bad shape or payload in a state")
    n = math.prod(shape)
    if dtype == "|b1":
        if len(raw) != (n + 7) // 8:
            raise StateError(f"a bool array of shape {tuple(shape)} with {len(raw)} bytes")
        return np.unpackbits(np.frombuffer(raw, dtype=np.uint8), count=n).astype(bool).reshape(shape)
    dt = np.dtype(dtype)
    if len(raw) != n * dt.itemsize:
        raise StateError(f"an array of shape {tuple(shape)} and dtype {dtype} with {len(raw)} bytes")
    return np.frombuffer(raw, dtype=dt).reshape(shape).copy()  # writable, owning its memory


def pack(state: Mapping[str, Any]) -> bytes:
    """A state dict as msgpack bytes (arrays as extensions)."""
    return msgpack.packb(state, default=_default, use_bin_type=True, strict_types=False)


def unpack(data: bytes) -> dict:
    """The state dict of `pack` (a `StateError` for anything else)."""
    try:
        out = msgpack.unpackb(data, raw=False, ext_hook=_ext, strict_map_key=True)
    except StateError:
        raise
    except Exception as exc:
        raise StateError(f"not a msgpack state ({type(exc).__name__})") from None
    if not isinstance(out, dict):
        raise StateError(f"a state must be a map, got {type(out).__name__}")
    return out


# -- reading a state ------------------------------------------------------------------------------
def _get(state: Any, key: str, where: str) -> Any:
    if not isinstance(state, dict):
        raise StateError(f"{where}: expected a map, got {type(state).__name__}")
    if key not in state:
        raise StateError(f"{where}.{key}: missing")
    return state[key]


def check_version(state: Any, where: str, expected: int) -> None:
    """The state's ``v`` must be ``expected`` (an older or newer layout is refused)."""
    v = _get(state, "v", where)
    if type(v) is not int or v != expected:
        raise StateError(f"{where}: state version {v!r}, this code reads version {expected}")


def mapping(state: Any, key: str, where: str) -> dict:
    v = _get(state, key, where)
    if not isinstance(v, dict):
        raise StateError(f"{where}.{key}: expected a map, got {type(v).__name__}")
    return v


def sequence(state: Any, key: str, where: str, *, opt: bool = False) -> list | None:
    v = _get(state, key, where)
    if opt and v is None:
        return None
    if not isinstance(v, list):
        raise StateError(f"{where}.{key}: expected a list, got {type(v).__name__}")
    return v


def integer(state: Any, key: str, where: str, *, opt: bool = False) -> int | None:
    v = _get(state, key, where)
    if opt and v is None:
        return None
    if type(v) is not int:
        raise StateError(f"{where}.{key}: expected an integer, got {type(v).__name__}")
    return v


def number(state: Any, key: str, where: str) -> float:
    v = _get(state, key, where)
    if type(v) not in (int, float):
        raise StateError(f"{where}.{key}: expected a number, got {type(v).__name__}")
    return float(v)


def opt_number(state: Any, key: str, where: str) -> float | None:
    return None if _get(state, key, where) is None else number(state, key, where)


def boolean(state: Any, key: str, where: str) -> bool:
    v = _get(state, key, where)
    if type(v) is not bool:
        raise StateError(f"{where}.{key}: expected true or false, got {type(v).__name__}")
    return v


def text(state: Any, key: str, where: str, *, opt: bool = False, choices: Sequence[str] | None = None):
    v = _get(state, key, where)
    if opt and v is None:
        return None
    if not isinstance(v, str) or (choices is not None and v not in choices):
        raise StateError(f"{where}.{key}: expected one of {list(choices)}" if choices else
                         f"{where}.{key}: expected a string, got {type(v).__name__}")
    return v


def array(state: Any, key: str, where: str, dtype: Any, shape: Sequence[int | None] | int | None = None,
          ) -> np.ndarray:
    """The array ``key`` of ``dtype``; ``shape``: the exact shape (None for any length of an axis),
    or just the number of dimensions."""
    v = _get(state, key, where)
    return _as_array(v, f"{where}.{key}", dtype, shape)


def opt_array(state: Any, key: str, where: str, dtype: Any, shape=None) -> np.ndarray | None:
    v = _get(state, key, where)
    return None if v is None else _as_array(v, f"{where}.{key}", dtype, shape)


def _as_array(v: Any, name: str, dtype: Any, shape) -> np.ndarray:
    dt = np.dtype(dtype)
    if not isinstance(v, np.ndarray):
        raise StateError(f"{name}: expected an array, got {type(v).__name__}")
    if v.dtype != dt:
        raise StateError(f"{name}: expected dtype {dt}, got {v.dtype}")
    if isinstance(shape, int):
        if v.ndim != shape:
            raise StateError(f"{name}: expected {shape} dimensions, got shape {v.shape}")
    elif shape is not None:
        ok = v.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, v.shape, strict=False))
        if not ok:
            want = ", ".join("*" if s is None else str(s) for s in shape)
            raise StateError(f"{name}: expected shape ({want}), got {v.shape}")
    return v
