"""ROS map_server maps: YAML subset, PGM/PNG reader, modes, flip/origin, OccupancyGrid, save."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from common.errors import MapError
from common.grid import GridMap
from common.maps import grid_from_occupancy, load_ros_map, read_map_yaml, save_ros_map

SHARED_MAPS = Path("/work/shared/maps")
if not SHARED_MAPS.is_dir():
    SHARED_MAPS = Path(__file__).resolve().parents[2] / "shared" / "maps"
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def write_pgm(path: Path, rows_top_first, *, maxval=255, plain=False, comment="") -> Path:
    a = np.asarray(rows_top_first, dtype=np.int64)
    h, w = a.shape
    head = "P2" if plain else "P5"
    header = f"{head}\n" + (f"# {comment}\n" if comment else "") + f"{w} {h}\n{maxval}\n"
    if plain:
        body = "\n".join(" ".join(str(v) for v in row) for row in a).encode() + b"\n"
    else:
        body = a.astype(np.uint8 if maxval < 256 else ">u2").tobytes()
    path.write_bytes(header.encode() + body)
    return path


def write_yaml(path: Path, image: str = "m.pgm", **over) -> Path:
    fields = {"image": image, "resolution": "0.1", "origin": "[0.0, 0.0, 0.0]", "negate": "0",
              "occupied_thresh": "0.65", "free_thresh": "0.25"}
    fields.update({k: str(v) for k, v in over.items()})
    lines = [f"{k}: {v}" for k, v in fields.items() if v != "DROP"]
    path.write_text("# test map\n" + "\n".join(lines) + "\n")
    return path


def trinary(grid: GridMap) -> np.ndarray:
    """100 occupied, 0 free, -1 unknown (row 0 = lowest y)."""
    return np.where(grid.occupied, 100, np.where(grid.free, 0, -1))


# -- trinary / thresholds / flip / origin -------------------------------------------------
def test_trinary_thresholds_and_flip(tmp_path):
    # top row: 0 -> occ 1.0; 89 -> 0.651 (occupied); 90 -> 0.647 (unknown)
    # bottom row: 191 -> 0.251 (unknown); 192 -> 0.247 (free); 254 -> free
    write_pgm(tmp_path / "m.pgm", [[0, 89, 90], [191, 192, 254]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml"))
    assert g.shape == (2, 3) and g.name == "m"
    # row 0 of the grid is the image's bottom row
    np.testing.assert_array_equal(trinary(g), [[-1, 0, 0], [100, 100, -1]])


def test_grey_205_is_free_with_nav2_default_thresh_and_unknown_with_0196(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[205, 205], [0, 254]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml"))
    assert g.free[1].all()  # (255 - 205) / 255 = 0.196 < 0.25: map_server calls it free
    g2 = load_ros_map(write_yaml(tmp_path / "m.yaml", free_thresh=0.196))
    assert g2.unknown[1].all() and g2.occupied[0, 0] and g2.free[0, 1]
    g3 = load_ros_map(tmp_path / "m.yaml", free_thresh_override=0.196)
    np.testing.assert_array_equal(trinary(g3), trinary(g2))


def test_negate_swaps_black_and_white(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[0, 255], [128, 0]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", negate=1))
    np.testing.assert_array_equal(trinary(g), [[-1, 0], [0, 100]])
    g_true = load_ros_map(write_yaml(tmp_path / "m.yaml", negate="true"))
    np.testing.assert_array_equal(trinary(g_true), trinary(g))


def test_origin_resolution_and_world_coordinates(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[254, 254, 0], [254, 254, 254]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", resolution=0.5, origin="[-1.0, 2, 0.0]"))
    assert g.resolution_m == 0.5 and g.origin_xy_m == (-1.0, 2.0)
    # the black pixel is the image's top-right = grid (1, 2); its centre in the world:
    np.testing.assert_allclose(g.points_from_cells([[1, 2]]), [[-1.0 + 2.5 * 0.5, 2.0 + 1.5 * 0.5]])
    assert g.occupied[1, 2] and not g.is_free_point(np.array([0.3, 2.9]))
    assert g.is_free_point(np.array([-0.9, 2.1]))


def test_origin_yaw_rotates_the_grid(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[254, 254], [254, 254]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", resolution=1.0, origin=f"[1.0, 0.0, {math.pi / 2}]"))
    np.testing.assert_allclose(g.points_from_cells([[0, 1]]), [[0.5, 1.5]], atol=1e-12)


def test_yaml_without_mode_is_trinary_and_comments_quotes_are_read(tmp_path):
    write_pgm(tmp_path / "pic.pgm", [[0, 254], [254, 254]])
    (tmp_path / "m.yaml").write_text(
        "image: 'pic.pgm'  # the picture\nresolution: 0.05\norigin: [-10.000000, -10.000000, 0.000000]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\n# end\n"
    )
    g = load_ros_map(tmp_path / "m.yaml")
    assert g.occupied[1, 0] and g.free.sum() == 3 and g.origin_xy_m == (-10.0, -10.0)
    doc = read_map_yaml(tmp_path / "m.yaml")
    assert doc["image"] == "pic.pgm" and doc["origin"] == [-10.0, -10.0, 0.0] and doc["negate"] == 0


def test_image_path_is_relative_to_the_yaml_folder(tmp_path, monkeypatch):
    sub = tmp_path / "maps"
    sub.mkdir()
    write_pgm(sub / "m.pgm", [[0, 254], [254, 0]])
    write_yaml(sub / "m.yaml")
    monkeypatch.chdir(tmp_path)
    g = load_ros_map("maps/m.yaml")
    np.testing.assert_array_equal(trinary(g), [[0, 100], [100, 0]])


# -- PGM variants ---------------------------------------------------------------------------
def test_plain_p2_with_comments_and_maxval(tmp_path):
    p = tmp_path / "m.pgm"
    p.write_bytes(b"P2\n# made by hand\n3 2 # size\n15\n0 15 8\n# middle\n15 1 0\n")
    g = load_ros_map(write_yaml(tmp_path / "m.yaml"))
    # shade v/15: 0 -> occ, 15 -> free, 8 -> occ 0.467 unknown, 1 -> occ 0.933 occupied
    np.testing.assert_array_equal(trinary(g), [[0, 100, 100], [100, 0, -1]])


def test_16_bit_pgm(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[0, 65535], [30000, 60000]], maxval=65535)
    g = load_ros_map(write_yaml(tmp_path / "m.yaml"))
    # 30000 / 65535 -> occ 0.542 unknown; 60000 -> occ 0.084 free
    np.testing.assert_array_equal(trinary(g), [[-1, 0], [100, 0]])
    write_pgm(tmp_path / "p.pgm", [[0, 65535], [30000, 60000]], maxval=65535, plain=True)
    g2 = load_ros_map(write_yaml(tmp_path / "p.yaml", image="p.pgm"))
    np.testing.assert_array_equal(trinary(g2), trinary(g))


def test_truncated_pgm_raises(tmp_path):
    p = write_pgm(tmp_path / "m.pgm", [[0, 254, 254], [254, 254, 254]])
    p.write_bytes(p.read_bytes()[:-2])
    with pytest.raises(MapError, match="truncated"):
        load_ros_map(write_yaml(tmp_path / "m.yaml"))


# -- scale / raw / PNG ---------------------------------------------------------------------
def test_scale_mode_png_alpha(tmp_path):
    rgba = np.array([[[0, 0, 0, 255], [255, 255, 255, 255]], [[128, 128, 128, 255], [255, 255, 255, 100]]],
                    dtype=np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "m.png")
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", image="m.png", mode="scale"))
    # bottom image row: mid grey is between thresholds -> unknown; transparent white -> unknown
    np.testing.assert_array_equal(trinary(g), [[-1, -1], [100, 0]])


def test_trinary_png_averages_alpha_in(tmp_path):
    rgba = np.array([[[255, 255, 255, 0], [255, 255, 255, 255]], [[0, 0, 0, 255], [0, 0, 0, 0]]],
                    dtype=np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "m.png")
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", image="m.png"))
    # transparent white: shade (3*1 + 0)/4 = 0.75 -> occ 0.25, not < 0.25 -> unknown
    # transparent black: shade 0 -> occupied; opaque black occupied; opaque white free
    np.testing.assert_array_equal(trinary(g), [[100, 100], [-1, 0]])


def test_rgb_png_uses_channel_mean(tmp_path):
    rgb = np.array([[[255, 0, 0], [255, 255, 255]], [[0, 0, 0], [250, 250, 250]]], dtype=np.uint8)
    Image.fromarray(rgb, "RGB").save(tmp_path / "m.png")
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", image="m.png"))
    # pure red: shade 1/3 -> occ 0.667 > 0.65 -> occupied
    np.testing.assert_array_equal(trinary(g), [[100, 0], [100, 0]])


def test_raw_mode_values_are_percentages(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[0, 100, 50], [30, 101, 255]])
    g = load_ros_map(write_yaml(tmp_path / "m.yaml", mode="raw", free_thresh=0.35))
    # 0, 30 -> free (< 35); 100 -> occupied (> 65); 50 -> unknown; 101, 255 -> not 0..100 -> unknown
    np.testing.assert_array_equal(trinary(g), [[0, -1, -1], [0, 100, -1]])


# -- errors ---------------------------------------------------------------------------------
_GOOD = {"image": "m.pgm", "resolution": "0.05", "origin": "[0, 0, 0]", "negate": "0",
         "occupied_thresh": "0.65", "free_thresh": "0.2"}


def _yaml_text(**over: str) -> str:
    fields = {**_GOOD, **over}
    return "".join(f"{k}: {v}\n" for k, v in fields.items() if v != "DROP")


BAD_YAML = [
    (_yaml_text(image="DROP"), "image"),
    (_yaml_text(resolution="-0.05"), "must lie in"),
    (_yaml_text(resolution="0"), "must lie in"),
    (_yaml_text(resolution="1e300"), "must lie in"),  # issue 18 row 9: an OverflowError traceback
    (_yaml_text(resolution="1e-9"), "must lie in"),
    (_yaml_text(origin="[1e300, 0, 0]"), "within"),
    (_yaml_text(resolution=".nan"), "finite"),
    (_yaml_text(origin="[0, .nan, 0]"), "finite"),
    (_yaml_text(origin="[0, 0]"), "origin"),
    (_yaml_text(occupied_thresh="1.5"), r"\[0, 1\]"),
    (_yaml_text(occupied_thresh="0.5", free_thresh="0.6"), "below"),
    (_yaml_text(mode="fancy"), "mode"),
    (_yaml_text(negate="2"), "negate"),
    (_yaml_text(negate="DROP"), "negate"),
    (_yaml_text(resolution="zero"), "number"),
    ("image: m.pgm\n  resolution: 0.05\n", "line 2"),
    ("image: m.pgm\nresolution 0.05\n", "line 2"),
    ("image: m.pgm\nimage: n.pgm\n", "repeated"),
    ("image: m.pgm\norigin: [0, [1], 2]\n", "flat"),
    ("image: m.pgm\norigin: {x: 1}\n", "line 2"),
    (_yaml_text(image="missing.pgm"), "does not exist"),
]


@pytest.mark.parametrize(("text", "match"), BAD_YAML)
def test_bad_yaml_raises_map_error_naming_the_file(tmp_path, text, match):
    write_pgm(tmp_path / "m.pgm", [[0, 254], [254, 254]])
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(MapError, match=match) as info:
        load_ros_map(p)
    assert "bad.yaml" in str(info.value) or "missing.pgm" in str(info.value)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"P5\n2 2\n255\n\x00", "truncated"),
        (b"P5\n2 2\n", "header"),
        (b"P5\n0 2\n255\n", "empty"),
        (b"P5\n2 2\n70000\n\x00\x00\x00\x00", "maxval"),
        (b"P2\n2 2\n10\n1 2 3 11\n", "maxval"),
        (b"P2\n2 2\n10\n1 2 x 1\n", "integer"),
        (b"P6\n2 2\n255\n" + bytes(12), "PGM"),
        (b"P5\n1 1\n255\n\x00", "too small"),
        (b"not an image at all", "decoded"),
    ],
)
def test_bad_images_raise_map_error(tmp_path, data, match):
    (tmp_path / "m.pgm").write_bytes(data)
    with pytest.raises(MapError, match=match) as info:
        load_ros_map(write_yaml(tmp_path / "m.yaml"))
    assert "m.pgm" in str(info.value)


def test_missing_yaml_and_directory(tmp_path):
    with pytest.raises(MapError, match="does not exist"):
        load_ros_map(tmp_path / "nope.yaml")
    with pytest.raises(MapError, match="directory"):
        load_ros_map(tmp_path)


# -- OccupancyGrid and save -----------------------------------------------------------------
def test_grid_from_occupancy_known_answer():
    values = np.array([[0, 24, 25, 65], [66, 100, -1, 50]], dtype=np.int8)
    g = grid_from_occupancy(values, resolution_m=0.1, origin_xy_m=(1.0, 2.0), name="og")
    # row 0 stays the lowest y (ROS data order): no flip
    np.testing.assert_array_equal(trinary(g), [[0, 0, -1, -1], [100, 100, -1, -1]])
    assert g.name == "og" and g.origin_xy_m == (1.0, 2.0)
    np.testing.assert_allclose(g.points_from_cells([[0, 0]]), [[1.05, 2.05]])


@pytest.mark.parametrize(
    ("values", "kwargs", "match"),
    [
        (np.array([[0, 101], [0, 0]]), {}, "0..100"),
        (np.array([[0, -2], [0, 0]]), {}, "0..100"),
        (np.zeros(4, dtype=np.int8), {}, "2-D"),
        (np.full((2, 2), 0.5), {}, "integers"),
        (np.zeros((2, 2), dtype=np.int8), {"resolution_m": 0.0}, "resolution"),
        (np.zeros((2, 2), dtype=np.int8), {"free_thresh": 0.9}, "below"),
    ],
)
def test_grid_from_occupancy_errors(values, kwargs, match):
    kw = {"resolution_m": 0.05, **kwargs}
    with pytest.raises(MapError, match=match):
        grid_from_occupancy(values, **kw)


@given(
    st.integers(2, 12), st.integers(2, 12), st.integers(0, 2**32 - 1),
    st.floats(0.01, 2.0), st.floats(-50, 50), st.floats(-50, 50), st.floats(-3.1, 3.1),
)
@FUZZ
def test_save_load_round_trip(tmp_path, h, w, seed, res, ox, oy, yaw):
    rng = np.random.default_rng(seed)
    values = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(h, w))
    g = grid_from_occupancy(values, resolution_m=res, origin_xy_m=(ox, oy), origin_yaw_rad=yaw, name="rt")
    save_ros_map(g, tmp_path / "rt.yaml")
    back = load_ros_map(tmp_path / "rt.yaml")
    np.testing.assert_array_equal(trinary(back), values)
    assert back.resolution_m == res and back.origin_xy_m == (ox, oy) and back.origin_yaw_rad == yaw


@given(st.integers(2, 10), st.integers(2, 10), st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_grid_from_occupancy_partitions_cells(h, w, seed):
    values = np.random.default_rng(seed).integers(-1, 101, size=(h, w))
    g = grid_from_occupancy(values, resolution_m=0.05)
    assert np.all(g.free ^ g.occupied ^ g.unknown)  # exactly one class per cell
    assert np.all(values[g.free] < 25) and np.all(values[g.occupied] > 65)
    assert np.all(g.unknown == ((values == -1) | ((values >= 25) & (values <= 65))))


# -- fuzz: only MapError escapes ----------------------------------------------------------
@given(st.binary(max_size=300))
@FUZZ
def test_fuzz_random_image_bytes(tmp_path, data):
    (tmp_path / "m.pgm").write_bytes(data)
    try:
        g = load_ros_map(write_yaml(tmp_path / "m.yaml"))
    except MapError as exc:
        assert "m.pgm" in str(exc) or "m.yaml" in str(exc)
    else:
        assert isinstance(g, GridMap)


@given(st.binary(max_size=120), st.sampled_from([b"P5", b"P2", b"P5\n3 2\n255\n", b"P2\n3 2\n9\n"]))
@FUZZ
def test_fuzz_pgm_like_bytes(tmp_path, tail, head):
    (tmp_path / "m.pgm").write_bytes(head + tail)
    with contextlib.suppress(MapError):
        load_ros_map(write_yaml(tmp_path / "m.yaml"))


_YAML_CHARS = list("imageresolutionorigin:[],.#- 0123456789\n'\"\tfx")
_YAMLISH = st.text(alphabet=st.sampled_from(_YAML_CHARS), max_size=200)


@given(_YAMLISH)
@FUZZ
def test_fuzz_yamlish_text(tmp_path, text):
    write_pgm(tmp_path / "m.pgm", [[0, 254], [254, 254]])
    (tmp_path / "f.yaml").write_text(text)
    try:
        load_ros_map(tmp_path / "f.yaml")
    except MapError as exc:
        assert "f.yaml" in str(exc) or "pgm" in str(exc) or str(tmp_path) in str(exc)


@given(st.integers(0, 400))
@FUZZ
def test_fuzz_truncated_valid_files(tmp_path, cut):
    write_pgm(tmp_path / "m.pgm", np.tile([[0, 254, 205, 10]], (6, 4)))
    yaml_text = write_yaml(tmp_path / "m.yaml").read_text()
    (tmp_path / "t.yaml").write_text(yaml_text[: cut % (len(yaml_text) + 1)])
    pgm = (tmp_path / "m.pgm").read_bytes()
    (tmp_path / "m.pgm").write_bytes(pgm[: cut % (len(pgm) + 1)])
    with contextlib.suppress(MapError):
        load_ros_map(tmp_path / "t.yaml")


# -- the real Nav2 maps -------------------------------------------------------------------
needs_shared = pytest.mark.skipif(not (SHARED_MAPS / "depot.yaml").exists(),
                                  reason=f"real maps folder {SHARED_MAPS} is absent")


@needs_shared
def test_real_depot_map():
    g = load_ros_map(SHARED_MAPS / "depot.yaml")
    assert g.shape == (307, 604) and g.resolution_m == 0.05 and g.origin_xy_m == (0.0, 0.0)
    # image pixel (row 150, col 1) is a black wall pixel -> grid row 307 - 1 - 150 = 156
    assert g.occupied[156, 1]
    assert not g.is_free_point(np.array([0.075, 156.5 * 0.05]))
    assert g.is_free_point(np.array([15.0, 7.7]))  # the hall's middle (image row 150, col 300)
    # a shelf corner: image (182, 354) black -> grid row 124
    assert g.occupied[124, 354]
    # free_thresh 0.25: the grey 205 pixels load as free, exactly as Nav2's map_server does
    assert g.unknown.sum() == 0 and g.free[306, 0]
    g196 = load_ros_map(SHARED_MAPS / "depot.yaml", free_thresh_override=0.196)
    assert g196.unknown.sum() == 8894 and g196.unknown[306, 0]


@needs_shared
def test_real_tb3_sandbox_map():
    g = load_ros_map(SHARED_MAPS / "tb3_sandbox.yaml")
    assert g.shape == (384, 384) and g.origin_xy_m == (-10.0, -10.0)
    assert g.unknown.sum() == 138683 and g.occupied.sum() == 870  # mostly unknown
    # image (132, 178) is black -> grid (251, 178), centre at (-1.075, 2.575)
    np.testing.assert_allclose(g.points_from_cells([[251, 178]]), [[-1.075, 2.575]])
    np.testing.assert_array_equal(g.cells_from_points(np.array([[-1.075, 2.575]])), [[251, 178]])
    assert g.occupied[251, 178]
    assert g.is_free_point(np.array([-0.375, -0.425]))  # image centre pixel is free
    assert not g.is_free_point(np.array([-9.9, 9.9]))  # top-left corner is unknown
    assert g.unknown[383, 0]


def test_yaml_crlf_document_marker_and_bool_negate(tmp_path):
    write_pgm(tmp_path / "m.pgm", [[0, 254], [254, 254]])
    (tmp_path / "m.yaml").write_bytes(
        b"---\r\nimage: m.pgm\r\nresolution: 0.05\r\norigin: [1, 2, 0]\r\nnegate: false\r\n"
        b"occupied_thresh: 0.65\r\nfree_thresh: 0.196\r\nextra_key: kept  # ignored by the loader\r\n"
    )
    g = load_ros_map(tmp_path / "m.yaml")
    assert g.origin_xy_m == (1.0, 2.0) and g.occupied[1, 0] and g.free.sum() == 3
    assert read_map_yaml(tmp_path / "m.yaml")["extra_key"] == "kept"


def test_a_huge_png_is_refused_from_its_header_before_decoding(tmp_path):
    """Issue 18 row 10: an 8000 x 8000 PNG of 79 KB took 2.8 GB to load, then MemoryError."""
    import tracemalloc

    Image.new("L", (8000, 8000), 254).save(tmp_path / "huge.png", optimize=True)
    assert (tmp_path / "huge.png").stat().st_size < 200_000
    tracemalloc.start()
    try:
        with pytest.raises(MapError, match="too large"):
            load_ros_map(write_yaml(tmp_path / "m.yaml", image="huge.png"))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2**20  # refused without decoding the pixels
