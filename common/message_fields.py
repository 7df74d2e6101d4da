"""How a wire message is declared and checked: field specs, the `Message` base, array coercion.

A message type is a frozen dataclass whose fields carry their wire form in the type hint (``float``,
``int``, ``bool``, ``str``, ``tuple[int, int]`` or an ``Annotated`` numpy array / list of arrays with
`Arr` / `ArrList`); `messages` declares the types, `Message.__post_init__` coerces and checks each
field (one `MessageError` sentence on bad input), and equality is bit-exact.

Pure module: numpy only (no zenoh, no msgpack).
"""

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Annotated, Any, ClassVar, get_args, get_origin

import numpy as np

from common.errors import UserInputError
from common.grid import MAX_MAP_CELLS

MAX_ARRAY_ELEMENTS = 10**7  # per array, and summed over a list of arrays
MAX_LIST_ITEMS = 10**5  # items in a list of arrays (polygons, cell sets)
MAX_STR_CHARS = 10**7  # characters in one string field
MAX_GRID_CELLS = MAX_MAP_CELLS  # H * W of a packed bit grid
_ALLOWED_DTYPES = frozenset({"|b1", "|u1", "<i4", "<i8", "<f4", "<f8"})
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


class MessageError(UserInputError):
    """A payload or a message value that is not a valid message of the expected type."""


@dataclass(frozen=True)
class Arr:
    """Annotation of an array field: dtype, shape (None = any length) and finiteness."""

    dtype: str  # numpy dtype string from the allow-list, e.g. "<f8"
    shape: tuple[int | None, ...]  # fixed sizes or None per axis
    finite: bool = True  # floats must be finite (no NaN/inf)
    nonneg: bool = False  # integers/floats must be >= 0


@dataclass(frozen=True)
class ArrList:
    """Annotation of a field holding a tuple of arrays, each following ``item``."""

    item: Arr


F64 = Annotated[np.ndarray, Arr("<f8", (None,))]
F64_XY = Annotated[np.ndarray, Arr("<f8", (None, 2))]
I64 = Annotated[np.ndarray, Arr("<i8", (None,))]
I64_NONNEG = Annotated[np.ndarray, Arr("<i8", (None,), nonneg=True)]
BOOL = Annotated[np.ndarray, Arr("|b1", (None,))]
BITS = Annotated[np.ndarray, Arr("|u1", (None,))]
RANGES = Annotated[np.ndarray, Arr("<f4", (None,), finite=False)]  # inf = no return, nan = invalid
RINGS = Annotated[tuple, ArrList(Arr("<f8", (None, 2)))]
CELL_SETS = Annotated[tuple, ArrList(Arr("<i4", (None, 2), nonneg=True))]
Shape2 = tuple[int, int]


def _fail(msg: str) -> MessageError:
    return MessageError(msg)


_DTYPES = MappingProxyType({name: np.dtype(name) for name in _ALLOWED_DTYPES})


def _coerce_array(value: Any, spec: Arr, where: str) -> np.ndarray:
    """Sender side: accept array-likes castable (same kind) to the spec dtype; then check."""
    dt = _DTYPES[spec.dtype]
    if type(value) is np.ndarray and value.dtype == dt:  # the common case: no conversion
        return _check_array(value, spec, where)
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise _fail(f"{where} is not an array ({exc})") from None
    if arr.dtype != dt:
        castable = arr.dtype != object and np.can_cast(arr.dtype, dt, casting="same_kind")
        if not castable and not (arr.size == 0 and arr.dtype == np.float64):  # np.asarray([]) is float64
            raise _fail(f"{where} must be an array of {dt.name}, got {arr.dtype.name}")
        arr = arr.astype(dt)
    return _check_array(arr, spec, where)


def _check_array(arr: np.ndarray, spec: Arr, where: str) -> np.ndarray:
    if arr.ndim != len(spec.shape):
        raise _fail(f"{where} must have {len(spec.shape)} dimension(s), got shape {arr.shape}")
    for axis, (got, want) in enumerate(zip(arr.shape, spec.shape, strict=True)):
        if want is not None and got != want:
            raise _fail(f"{where} must have size {want} on axis {axis}, got shape {arr.shape}")
    if arr.size > MAX_ARRAY_ELEMENTS:
        raise _fail(f"{where} has {arr.size} elements, more than the limit {MAX_ARRAY_ELEMENTS}")
    if arr.size:
        kind = arr.dtype.kind
        finite = kind == "f" and spec.finite
        nonneg = spec.nonneg and kind in "if"
        if finite or nonneg:
            # min and max are NaN when any element is: one pass each, no temporaries
            lo = arr.min()
            if finite and not (math.isfinite(lo) and math.isfinite(arr.max())):
                raise _fail(f"{where} must contain only finite values")
            # (a NaN, allowed where finite=False, is not negative)
            if nonneg and (lo < 0 if kind == "i" or finite else bool((arr < 0).any())):
                raise _fail(f"{where} must contain only non-negative values")
    return arr if arr.flags.c_contiguous else np.ascontiguousarray(arr)


def _array_from_wire(raw: Any, spec: Arr, where: str) -> np.ndarray:
    """Receiver side: exactly {"dtype", "shape", "data"} with the spec dtype and matching length."""
    if type(raw) is not dict or set(raw) != {"dtype", "shape", "data"}:
        raise _fail(f"{where} must be an array map with exactly the keys dtype, shape and data")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    if type(dtype) is not str or dtype not in _ALLOWED_DTYPES:
        raise _fail(f"{where} has dtype {dtype!r}, not one of the allowed {sorted(_ALLOWED_DTYPES)}")
    if dtype != spec.dtype:
        raise _fail(f"{where} must have dtype {spec.dtype!r}, got {dtype!r}")
    if type(shape) is not list or not all(type(s) is int and s >= 0 for s in shape):
        raise _fail(f"{where} shape must be a list of non-negative integers")
    if len(shape) != len(spec.shape):
        raise _fail(f"{where} must have {len(spec.shape)} dimension(s), got shape {shape}")
    n = math.prod(shape)
    if n > MAX_ARRAY_ELEMENTS:
        raise _fail(f"{where} has {n} elements, more than the limit {MAX_ARRAY_ELEMENTS}")
    if type(data) is not bytes:
        raise _fail(f"{where} data must be bytes")
    dt = np.dtype(dtype)
    if len(data) != n * dt.itemsize:
        raise _fail(f"{where} data has {len(data)} bytes, expected {n * dt.itemsize} for shape {shape}")
    if dt.kind == "b" and data.translate(None, b"\x00\x01"):
        raise _fail(f"{where} bool data must contain only bytes 0 and 1")
    for axis, (got, want) in enumerate(zip(shape, spec.shape, strict=True)):
        if want is not None and got != want:
            raise _fail(f"{where} must have size {want} on axis {axis}, got shape {tuple(shape)}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)  # contiguous and read-only
    if n and dt.kind == "f" and spec.finite and not np.isfinite(arr).all():
        raise _fail(f"{where} must contain only finite values")
    if n and spec.nonneg and dt.kind in "if" and (arr < 0).any():
        raise _fail(f"{where} must contain only non-negative values")
    return arr


@dataclass(frozen=True)
class _FieldSpec:
    name: str
    kind: str  # "float" | "int" | "bool" | "str" | "shape2" | "array" | "arrlist"
    arr: Arr | None = None

    def coerce(self, value: Any, where: str) -> Any:
        """Sender side: normalise Python / numpy scalars and arrays; check."""
        k = self.kind
        # exact-type fast paths (most values): the same result as the checks below
        tv = type(value)
        if tv is float and k == "float":
            if math.isfinite(value):
                return value
        elif tv is int and k == "int":
            if _INT64_MIN <= value <= _INT64_MAX:
                return value
        elif tv is bool and k == "bool":
            return value
        if k == "float":
            real = isinstance(value, int | float | np.integer | np.floating)
            if isinstance(value, bool | np.bool_) or not real:
                raise _fail(f"{where} must be a float, got {type(value).__name__}")
            value = float(value)
            if not math.isfinite(value):
                raise _fail(f"{where} must be a finite float, got {value}")
            return value
        if k == "int":
            if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
                raise _fail(f"{where} must be an integer, got {type(value).__name__}")
            value = int(value)
            if not _INT64_MIN <= value <= _INT64_MAX:
                raise _fail(f"{where} must fit in 64 bits, got {value}")
            return value
        if k == "bool":
            if not isinstance(value, bool | np.bool_):
                raise _fail(f"{where} must be a bool, got {type(value).__name__}")
            return bool(value)
        if k == "str":
            if not isinstance(value, str):
                raise _fail(f"{where} must be a string, got {type(value).__name__}")
            if len(value) > MAX_STR_CHARS:
                raise _fail(f"{where} is longer than {MAX_STR_CHARS} characters")
            return value
        if k == "shape2":
            if not isinstance(value, tuple | list) or len(value) != 2:
                raise _fail(f"{where} must be a pair of integers (H, W)")
            out = tuple(self._int_item(v, where) for v in value)
            if out[0] < 0 or out[1] < 0:
                raise _fail(f"{where} must be non-negative, got {out}")
            return out
        if k == "array":
            return _coerce_array(value, self.arr, where)
        # arrlist
        if isinstance(value, np.ndarray) or not isinstance(value, tuple | list):
            raise _fail(f"{where} must be a list of arrays")
        if len(value) > MAX_LIST_ITEMS:
            raise _fail(f"{where} has more than {MAX_LIST_ITEMS} arrays")
        out = tuple(_coerce_array(v, self.arr, f"{where}[{i}]") for i, v in enumerate(value))
        if sum(a.size for a in out) > MAX_ARRAY_ELEMENTS:
            raise _fail(f"{where} holds more than {MAX_ARRAY_ELEMENTS} elements in total")
        return out

    @staticmethod
    def _int_item(v: Any, where: str) -> int:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            raise _fail(f"{where} must be a pair of integers (H, W)")
        return int(v)

    def to_wire(self, value: Any) -> Any:
        if self.kind == "array":
            return _array_to_wire(value)
        if self.kind == "arrlist":
            return [_array_to_wire(a) for a in value]
        if self.kind == "shape2":
            return list(value)
        return value

    def from_wire(self, raw: Any, where: str) -> Any:
        """Receiver side: the exact wire type, no conversions, and every check of ``coerce``.

        ``decode`` builds the message from these values without running ``coerce`` again.
        """
        k = self.kind
        if k in ("float", "int", "bool", "str"):
            want = _WIRE_TYPES[k]
            if type(raw) is not want:
                raise _fail(f"{where} must be a {k} on the wire, got {type(raw).__name__}")
            if k == "float" and not math.isfinite(raw):
                raise _fail(f"{where} must be a finite float, got {raw}")
            if k == "int" and not _INT64_MIN <= raw <= _INT64_MAX:
                raise _fail(f"{where} must fit in 64 bits, got {raw}")
            if k == "str" and len(raw) > MAX_STR_CHARS:
                raise _fail(f"{where} is longer than {MAX_STR_CHARS} characters")
            return raw
        if k == "shape2":
            if type(raw) is not list or len(raw) != 2 or not all(type(v) is int for v in raw):
                raise _fail(f"{where} must be a list of two integers on the wire")
            if raw[0] < 0 or raw[1] < 0:
                raise _fail(f"{where} must be non-negative, got {tuple(raw)}")
            return tuple(raw)
        if k == "array":
            return _array_from_wire(raw, self.arr, where)
        if type(raw) is not list:
            raise _fail(f"{where} must be a list of arrays on the wire")
        if len(raw) > MAX_LIST_ITEMS:
            raise _fail(f"{where} has more than {MAX_LIST_ITEMS} arrays")
        out = tuple(_array_from_wire(v, self.arr, f"{where}[{i}]") for i, v in enumerate(raw))
        if sum(a.size for a in out) > MAX_ARRAY_ELEMENTS:
            raise _fail(f"{where} holds more than {MAX_ARRAY_ELEMENTS} elements in total")
        return out


_WIRE_TYPES = MappingProxyType({"float": float, "int": int, "bool": bool, "str": str})


def _array_to_wire(arr: np.ndarray) -> dict:
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


def _spec_from_hint(name: str, hint: Any) -> _FieldSpec:
    if get_origin(hint) is Annotated:
        meta = get_args(hint)[1]
        if isinstance(meta, Arr):
            return _FieldSpec(name, "array", meta)
        return _FieldSpec(name, "arrlist", meta.item)
    if hint == Shape2:
        return _FieldSpec(name, "shape2")
    return _FieldSpec(name, {float: "float", int: "int", bool: "bool", str: "str"}[hint])


def _bits_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_bits_equal(x, y) for x, y in zip(a, b, strict=True))
    if type(a) is float and type(b) is float:
        return math.copysign(1.0, a) == math.copysign(1.0, b) and a == b
    return type(a) is type(b) and a == b


class Message:
    """Base of every wire message: validation on construction, bit-exact equality."""

    _specs: ClassVar[tuple[_FieldSpec, ...]] = ()

    _wheres: ClassVar[tuple[str, ...]] = ()  # "Type.field" of each spec, for error messages

    def __post_init__(self) -> None:
        cls = type(self)
        for spec, where in zip(cls._specs, cls._wheres, strict=True):
            value = spec.coerce(getattr(self, spec.name), where)
            object.__setattr__(self, spec.name, value)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of one message type (overridden where needed)."""
        if hasattr(self, "step") and self.step < 0:
            raise _fail(f"{type(self).__name__}.step must be non-negative, got {self.step}")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_bits_equal(getattr(self, s.name), getattr(other, s.name)) for s in self._specs)

    __hash__ = None  # type: ignore[assignment]  # arrays make messages unhashable


def _same_length(msg: Message, names: tuple[str, ...]) -> int:
    lengths = {n: len(getattr(msg, n)) for n in names}
    if len(set(lengths.values())) > 1:
        raise _fail(f"{type(msg).__name__} fields {', '.join(names)} must have equal lengths, got {lengths}")
    return next(iter(lengths.values()))


def _at_most(msg: Message, name: str, count: int, limit: int) -> None:
    if count > limit:
        raise _fail(f"{type(msg).__name__}.{name} holds {count} items, more than the limit {limit}")


def _packed_len(shape: tuple[int, int]) -> int:
    return (shape[0] * shape[1] + 7) // 8


def _check_bits(msg: Message, names: tuple[str, ...]) -> None:
    cls = type(msg).__name__
    shape = msg.shape  # type: ignore[attr-defined]
    if shape[0] * shape[1] > MAX_GRID_CELLS:
        raise _fail(f"{cls}.shape {shape} has more than {MAX_GRID_CELLS} cells")
    for n in names:
        if len(getattr(msg, n)) != _packed_len(shape):
            raise _fail(f"{cls}.{n} must hold {_packed_len(shape)} packed bytes for shape {shape}")


def _pack(mask: np.ndarray) -> np.ndarray:
    return np.packbits(np.asarray(mask, dtype=bool).ravel())


def _unpack(bits: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return np.unpackbits(bits, count=shape[0] * shape[1]).astype(bool).reshape(shape)


