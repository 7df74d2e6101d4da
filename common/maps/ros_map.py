"""ROS map_server maps (YAML + PGM/PNG) and nav_msgs/OccupancyGrid arrays -> `GridMap`.

The MADA paper (Marchukov & Montano, Sec. 6 and 8.1.1) starts from a static occupancy
map of the scenario, as a ROS robot gets it from map_server. This module reads such maps
with the semantics of nav2_map_server ``map_io.cpp`` (``loadMapFromFile``):

- ``shade`` = mean of the pixel's colour channels scaled to [0, 1] (in trinary mode an
  alpha channel, if present, is averaged in as a fourth channel);
- ``occ = shade`` if ``negate`` else ``1 - shade`` (i.e. p = (255 - v) / 255 for 8 bits);
- trinary / scale: occupied if ``occ > occupied_thresh``, free if ``occ < free_thresh``,
  else unknown; in scale mode a non-opaque pixel is unknown, and the in-between values
  (which map_server scales to 1..99) are unknown here, since a `GridMap` is trinary;
- raw: ``round(shade * 255)`` in 0..100 is an occupancy percentage, other values are
  unknown; the percentages are then thresholded like an OccupancyGrid
  (`grid_from_occupancy`) with the YAML thresholds.

The image's first row is the top of the map (highest y); it is flipped so that row 0 is
the lowest y (see `common/grid.py`). PGM (P5 binary, P2 plain; maxval up to 65535) is
parsed here; other formats (PNG, ...) go through Pillow. Every failure raises `MapError`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import MappingProxyType

import numpy as np

from common.errors import MapError
from common.grid import MAX_EXTENT_M, MAX_MAP_CELLS, MAX_RESOLUTION_M, MIN_RESOLUTION_M, GridMap

__all__ = ["grid_from_occupancy", "load_ros_map", "read_map_yaml", "save_ros_map"]

_MODES = ("trinary", "scale", "raw")
_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MAX_FILE_BYTES = 512 * 1024 * 1024  # refuse absurd files before reading them
_MAX_CELLS = MAX_MAP_CELLS  # checked on the image header, before any pixel is decoded

# -- tiny YAML subset --------------------------------------------------------------------
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUM_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_INT_RE = re.compile(r"[-+]?\d+")
_SPECIAL_FLOATS = MappingProxyType({
    ".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan, ".inf": math.inf, ".Inf": math.inf,
    ".INF": math.inf, "+.inf": math.inf, "+.Inf": math.inf, "+.INF": math.inf, "-.inf": -math.inf,
    "-.Inf": -math.inf, "-.INF": -math.inf})
_BOOLS = MappingProxyType({"true": True, "True": True, "TRUE": True, "false": False, "False": False,
                          "FALSE": False})
_PLAIN_FORBIDDEN_START = frozenset("[]{}&*!|>'\"%@`,?:-#")


def _strip_comment(line: str) -> str:
    """Remove a ``#`` comment (at line start or after whitespace, outside quotes)."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"" and line[:i].rstrip()[-1:] in (":", ",", "["):
            quote = ch  # a quoted scalar starts right after ':' / ',' / '['
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _parse_scalar(text: str, where: str) -> object:
    if _INT_RE.fullmatch(text):
        return int(text)
    if _NUM_RE.fullmatch(text):
        return float(text)
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    if text in _BOOLS:
        return _BOOLS[text]
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        inner = text[1:-1]
        if text[0] in inner or "\\" in inner:
            raise MapError(f"{where}: quoted strings with escapes or inner quotes are not supported")
        return inner
    if not text or text[0] in _PLAIN_FORBIDDEN_START or ": " in text or text.endswith(":"):
        raise MapError(f"{where}: {text!r} is not a plain value (number, true/false, string or [list])")
    return text


def _parse_value(text: str, where: str) -> object:
    if text.startswith("["):
        if not text.endswith("]"):
            raise MapError(f"{where}: a list must be written [a, b, c] on one line")
        inner = text[1:-1].strip()
        if not inner:
            return []
        items = [item.strip() for item in inner.split(",")]
        if any(not item or item[0] in "[]{}" for item in items):
            raise MapError(f"{where}: only flat lists of numbers are supported")
        return [_parse_scalar(item, where) for item in items]
    return _parse_scalar(text, where)


def read_map_yaml(yaml_path: str | Path) -> dict[str, object]:
    """Parse the flat ``key: value`` YAML subset of map_server files (``#`` comments allowed).

    Values are ints, floats (``.nan``/``.inf`` included, rejected later), true/false,
    plain or quoted strings, and one-line flat lists ``[a, b, c]``. Anything else
    (indentation, nested maps, multi-line values, duplicate keys) raises `MapError`.
    """
    path = Path(yaml_path)
    text = _read_text(path, "map YAML")
    out: dict[str, object] = {}
    lines = text.splitlines()
    for lineno, raw in enumerate(lines, start=1):
        where = f"map YAML {str(path)!r} line {lineno}"
        line = _strip_comment(raw).rstrip()
        if not line.strip():
            continue
        if lineno == 1 and line.strip() == "---":
            continue
        if line[0] in " \t":
            raise MapError(f"{where}: indented or nested YAML is not supported")
        key, sep, value = line.partition(":")
        if not sep or not _KEY_RE.fullmatch(key):
            raise MapError(f"{where}: expected 'key: value', got {raw.strip()!r}")
        if value and value[0] not in " \t":
            raise MapError(f"{where}: expected a space after ':'")
        value = value.strip()
        if not value:
            raise MapError(f"{where}: key {key!r} has no value")
        if key in out:
            raise MapError(f"{where}: key {key!r} is repeated")
        out[key] = _parse_value(value, where)
    return out


def _read_text(path: Path, what: str) -> str:
    data = _read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MapError(f"{what} {str(path)!r} is not UTF-8 text") from exc


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        if path.exists() and not path.is_dir() and not path.is_file():
            raise MapError(f"{what} {str(path)!r} is not a regular file")
        size = path.stat().st_size
        if size > _MAX_FILE_BYTES:
            raise MapError(f"{what} {str(path)!r} is too large ({size} bytes)")
        return path.read_bytes()
    except FileNotFoundError as exc:
        raise MapError(f"{what} {str(path)!r} does not exist") from exc
    except IsADirectoryError as exc:
        raise MapError(f"{what} {str(path)!r} is a directory, not a file") from exc
    except OSError as exc:
        raise MapError(f"{what} {str(path)!r} cannot be read: {exc.strerror or exc}") from exc


# -- images ---------------------------------------------------------------------------------
_PNM_WS = b" \t\r\n\v\f"


def _pgm_header(data: bytes, path: Path) -> tuple[bytes, int, int, int, int]:
    """(magic, width, height, maxval, offset of the raster)."""
    pos = 2
    fields: list[int] = []
    n = len(data)
    while len(fields) < 3:
        while pos < n and (data[pos] in _PNM_WS or data[pos] == ord("#")):
            if data[pos] == ord("#"):
                while pos < n and data[pos] not in b"\r\n":
                    pos += 1
            else:
                pos += 1
        start = pos
        while pos < n and 48 <= data[pos] <= 57 and pos - start < 12:
            pos += 1
        if pos == start or (pos < n and data[pos] not in _PNM_WS and data[pos] != ord("#")):
            raise MapError(f"PGM image {str(path)!r} has a bad or truncated header")
        fields.append(int(data[start:pos]))
    if pos >= n or data[pos] not in _PNM_WS:
        raise MapError(f"PGM image {str(path)!r} has a truncated header")
    width, height, maxval = fields
    if width < 1 or height < 1:
        raise MapError(f"PGM image {str(path)!r} has an empty size {width} x {height}")
    if width * height > _MAX_CELLS:
        raise MapError(f"PGM image {str(path)!r} is too large ({width} x {height})")
    if not 1 <= maxval <= 65535:
        raise MapError(f"PGM image {str(path)!r} has maxval {maxval} outside 1..65535")
    return data[:2], width, height, maxval, pos + 1


def _read_pgm(data: bytes, path: Path) -> tuple[np.ndarray, None]:
    """PGM -> (shade in [0, 1] float [H, W] with the image's row order, no alpha)."""
    magic, width, height, maxval, off = _pgm_header(data, path)
    count = width * height
    if magic == b"P5":
        bpp = 1 if maxval < 256 else 2
        raster = data[off : off + count * bpp]
        if len(raster) < count * bpp:
            raise MapError(
                f"PGM image {str(path)!r} is truncated: {len(raster)} of {count * bpp} raster bytes"
            )
        values = np.frombuffer(raster, dtype=np.uint8 if bpp == 1 else ">u2").astype(np.int64)
    else:  # P2
        body = re.sub(rb"#[^\r\n]*", b" ", data[off:])
        tokens = body.split()
        if len(tokens) < count:
            raise MapError(f"PGM image {str(path)!r} is truncated: {len(tokens)} of {count} values")
        tokens = tokens[:count]
        if not all(t.isdigit() for t in tokens) or any(len(t) > 6 for t in tokens):
            raise MapError(f"PGM image {str(path)!r} has a raster value that is not a small integer")
        values = np.array(tokens).astype(np.int64)
    if values.max(initial=0) > maxval:
        raise MapError(f"PGM image {str(path)!r} has a value above its maxval {maxval}")
    return (values.reshape(height, width) / float(maxval)), None


def _read_with_pillow(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Any Pillow image -> (rgb shade [H, W, 3] in [0, 1], alpha [H, W] in [0, 1] or None)."""
    import io

    from PIL import Image

    try:
        with Image.open(io.BytesIO(data)) as img:
            width, height = img.size  # from the header: a small file may declare a huge image
            if width * height > _MAX_CELLS:
                raise MapError(
                    f"map image {str(path)!r} is too large ({width} x {height}, more than {_MAX_CELLS} cells)"
                )
            img.load()
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                gray = np.asarray(img).astype(np.float64) / 65535.0
                if mode == "I" and (gray.min(initial=0) < 0 or gray.max(initial=0) > 1):
                    raise MapError(f"map image {str(path)!r} has 32-bit values outside 0..65535")
                return np.repeat(gray[:, :, None], 3, axis=2), None
            has_alpha = mode in ("RGBA", "LA", "PA", "La", "RGBa") or (
                mode == "P" and "transparency" in img.info
            )
            conv = img.convert("RGBA" if has_alpha else "RGB")
            arr = np.asarray(conv).astype(np.float64) / 255.0
    except MapError:
        raise
    except Exception as exc:  # Pillow raises many types (OSError, ValueError, SyntaxError, ...)
        raise MapError(f"map image {str(path)!r} cannot be decoded: {exc}") from exc
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise MapError(f"map image {str(path)!r} has no pixels")
    return arr[:, :, :3], (arr[:, :, 3] if has_alpha else None)


def _read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    data = _read_bytes(path, "map image")
    if len(data) >= 2 and data[:1] == b"P" and data[1:2] in (b"2", b"5"):
        return _read_pgm(data, path)
    if len(data) >= 2 and data[:1] == b"P" and data[1:2] in b"134567":
        raise MapError(f"map image {str(path)!r} is a Netpbm format other than PGM (P2/P5)")
    return _read_with_pillow(data, path)


# -- YAML fields -----------------------------------------------------------------------------
def _number(doc: dict[str, object], key: str, path: Path) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapError(f"map YAML {str(path)!r}: {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise MapError(f"map YAML {str(path)!r}: {key} must be finite, got {value}")
    return value


def _check_resolution(resolution_m: float, where: str) -> None:
    if not MIN_RESOLUTION_M <= resolution_m <= MAX_RESOLUTION_M:
        raise MapError(
            f"{where}: resolution must lie in [{MIN_RESOLUTION_M:g}, {MAX_RESOLUTION_M:g}] m, "
            f"got {resolution_m:g}"
        )


def _check_thresholds(occupied_thresh: float, free_thresh: float, where: str) -> None:
    for name, v in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise MapError(f"{where}: {name} must lie in [0, 1], got {v}")
    if free_thresh >= occupied_thresh:
        raise MapError(
            f"{where}: free_thresh ({free_thresh}) must be below occupied_thresh ({occupied_thresh})"
        )


def load_ros_map(yaml_path: str | Path, *, free_thresh_override: float | None = None) -> GridMap:
    """Load a map_server YAML and its image as a `GridMap` named after the YAML file.

    ``free_thresh_override`` replaces the YAML's ``free_thresh`` (e.g. 0.196 for Nav2 maps
    saved with ``free_thresh: 0.25``, whose grey 205 "unknown" pixels would otherwise load
    as free, exactly as in Nav2); None keeps the file's value.
    """
    path = Path(yaml_path)
    doc = read_map_yaml(path)
    where = f"map YAML {str(path)!r}"
    for key in _REQUIRED_KEYS:
        if key not in doc:
            raise MapError(f"{where} has no '{key}' key")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"{where}: image must be a file name, got {image!r}")
    resolution_m = _number(doc, "resolution", path)
    _check_resolution(resolution_m, where)
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(f"{where}: origin must be a list [x, y, yaw], got {origin!r}")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in origin):
        raise MapError(f"{where}: origin must hold three numbers, got {origin!r}")
    ox, oy, oyaw = (float(v) for v in origin)
    if not all(math.isfinite(v) for v in (ox, oy, oyaw)) or max(abs(ox), abs(oy)) > MAX_EXTENT_M:
        raise MapError(f"{where}: origin must be finite and within {MAX_EXTENT_M:g} m, got {origin!r}")
    negate = doc["negate"]
    if negate not in (0, 1) or (isinstance(negate, float)):
        raise MapError(f"{where}: negate must be 0, 1, true or false, got {negate!r}")
    occupied_thresh = _number(doc, "occupied_thresh", path)
    free_thresh = _number(doc, "free_thresh", path) if free_thresh_override is None else free_thresh_override
    _check_thresholds(occupied_thresh, free_thresh, where)
    mode = doc.get("mode", "trinary")
    if mode not in _MODES:
        raise MapError(f"{where}: mode must be trinary, scale or raw, got {mode!r}")

    image_path = Path(image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    rgb, alpha = _read_image(image_path)
    shade_rgb = rgb if rgb.ndim == 2 else rgb.mean(axis=2)  # mean of the colour channels
    # in trinary mode map_server averages alpha in as a fourth channel
    shade = (3.0 * shade_rgb + alpha) / 4.0 if mode == "trinary" and alpha is not None else shade_rgb
    occ = shade if negate else 1.0 - shade

    if mode == "raw":
        percent = np.floor(shade_rgb * 255.0 + 0.5)
        values = np.where((percent >= 0) & (percent <= 100), percent, -1).astype(np.int16)
        occupied = values > occupied_thresh * 100.0
        free = (values >= 0) & (values < free_thresh * 100.0)
    else:
        occupied = occ > occupied_thresh
        free = occ < free_thresh
        if mode == "scale" and alpha is not None:
            opaque = alpha >= 1.0
            occupied &= opaque
            free &= opaque
    h, w = occupied.shape
    if min(h, w) < 2:
        raise MapError(f"map image {str(image_path)!r} is too small ({w} x {h})")
    if max(h, w) * resolution_m > MAX_EXTENT_M:
        wide = max(h, w) * resolution_m
        raise MapError(f"{where}: the map is {wide:g} m wide, more than {MAX_EXTENT_M:g} m")
    return GridMap(
        name=path.stem,
        free=np.ascontiguousarray(free[::-1]),
        occupied=np.ascontiguousarray(occupied[::-1]),
        resolution_m=resolution_m,
        origin_xy_m=(ox, oy),
        origin_yaw_rad=oyaw,
    )


def grid_from_occupancy(
    values: np.ndarray,
    *,
    resolution_m: float,
    origin_xy_m: tuple[float, float] = (0.0, 0.0),
    origin_yaw_rad: float = 0.0,
    name: str = "occupancy_grid",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> GridMap:
    """A nav_msgs/OccupancyGrid's data as [H, W] ints (row 0 = lowest y, ROS order) -> `GridMap`.

    Values are occupancy percentages 0..100 or -1 (unknown); occupied if
    ``v / 100 > occupied_thresh``, free if ``v / 100 < free_thresh``, unknown otherwise.
    Reshape the flat ``data`` with ``.reshape(info.height, info.width)`` first.
    """
    where = f"occupancy grid {name!r}"
    arr = np.asarray(values)
    if arr.ndim != 2:
        raise MapError(f"{where}: values must be a 2-D [height, width] array, got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        integral = arr.dtype.kind == "f" and bool(np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)))
        if not integral:
            raise MapError(f"{where}: values must be integers (0..100 or -1), got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    bad = (arr < -1) | (arr > 100)
    if np.any(bad):
        raise MapError(f"{where}: values must be 0..100 or -1, found {int(arr[bad][0])}")
    _check_thresholds(float(occupied_thresh), float(free_thresh), where)
    if not (isinstance(resolution_m, (int, float)) and math.isfinite(resolution_m) and resolution_m > 0):
        raise MapError(f"{where}: resolution_m must be a positive number, got {resolution_m!r}")
    _check_resolution(float(resolution_m), where)
    if arr.size > MAX_MAP_CELLS:
        raise MapError(f"{where}: {arr.shape[1]} x {arr.shape[0]} is more than {MAX_MAP_CELLS} cells")
    occupied = arr > occupied_thresh * 100.0
    free = (arr >= 0) & (arr < free_thresh * 100.0)
    return GridMap(
        name=name,
        free=free,
        occupied=occupied,
        resolution_m=float(resolution_m),
        origin_xy_m=(float(origin_xy_m[0]), float(origin_xy_m[1])),
        origin_yaw_rad=float(origin_yaw_rad),
    )


# map_saver's trinary pixel values and the (ROS 1 / fixed Nav2) thresholds that read them back.
_FREE_PIXEL, _OCCUPIED_PIXEL, _UNKNOWN_PIXEL = 254, 0, 205
_SAVE_OCCUPIED_THRESH, _SAVE_FREE_THRESH = 0.65, 0.196


def save_ros_map(grid: GridMap, yaml_path: str | Path) -> Path:
    """Write ``grid`` as a trinary P5 PGM (``<stem>.pgm`` beside the YAML) and its YAML.

    Pixels: free 254, occupied 0, unknown 205; thresholds 0.65 / 0.196 so that the grey
    205 reads back as unknown (as ROS 1 map_saver writes). Returns the PGM path.
    """
    path = Path(yaml_path)
    pgm_path = path.with_suffix(".pgm")
    pixels = np.full(grid.shape, _UNKNOWN_PIXEL, dtype=np.uint8)
    pixels[grid.free] = _FREE_PIXEL
    pixels[grid.occupied] = _OCCUPIED_PIXEL
    h, w = grid.shape
    header = f"P5\n# mada save_ros_map {grid.name}\n{w} {h}\n255\n".encode("ascii")
    ox, oy = grid.origin_xy_m
    text = (
        f"image: {pgm_path.name}\n"
        "mode: trinary\n"
        f"resolution: {grid.resolution_m!r}\n"
        f"origin: [{float(ox)!r}, {float(oy)!r}, {float(grid.origin_yaw_rad)!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {_SAVE_OCCUPIED_THRESH}\n"
        f"free_thresh: {_SAVE_FREE_THRESH}\n"
    )
    try:
        pgm_path.write_bytes(header + np.ascontiguousarray(pixels[::-1]).tobytes())
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise MapError(f"map {str(path)!r} cannot be written: {exc.strerror or exc}") from exc
    return pgm_path
