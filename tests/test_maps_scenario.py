"""Scenarios: built-ins (Sec. 8.1.1, Fig. 16), scenario TOML, plain maps, start parsing."""

from __future__ import annotations

import contextlib
import importlib.util
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from shapely.geometry import Polygon, box

from common.errors import MapError, ScenarioError
from common.geometry import Pose2D
from common.grid import GridMap
from common.maps import Scenario, load_scenario, parse_start, save_ros_map
from common.maps.scenario import DATA_DIR, clearance_m, default_start, region_cells

ROOT = Path(__file__).resolve().parents[1]
SHARED_MAPS = Path("/work/shared/maps")
if not SHARED_MAPS.is_dir():
    SHARED_MAPS = ROOT.parent / "shared" / "maps"
FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _tool():
    path = ROOT / "tools" / "make_builtin_maps.py"
    spec = importlib.util.spec_from_file_location("make_builtin_maps", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def small() -> Scenario:
    return load_scenario("small")


@pytest.fixture(scope="module")
def large() -> Scenario:
    return load_scenario("large")


# -- built-ins ----------------------------------------------------------------------------
def test_small_sizes_and_settings(small):
    g = small.grid
    assert g.shape == (438, 626) and g.resolution_m == 0.05 and g.origin_xy_m == (0.0, 0.0)
    np.testing.assert_allclose(g.size_m, (31.3, 21.9))
    assert small.name == "small" and small.visibility_range_m == 30.0
    assert dict(small.obstacle_presets) == {"non_dense": 10, "dense": 25}
    assert 2 <= len(small.people_regions) <= 4


def test_large_sizes_and_settings(large):
    g = large.grid
    assert g.shape == (749, 1032) and g.resolution_m == 0.05
    np.testing.assert_allclose(g.size_m, (51.6, 37.45))  # 37.425 m is not a whole number of cells
    assert large.visibility_range_m == 10.0
    assert dict(large.obstacle_presets) == {"non_dense": 20, "dense": 40}
    assert 2 <= len(large.people_regions) <= 4


@pytest.mark.parametrize("name", ["small", "large"])
def test_builtin_start_regions_connected_for_the_robot(name, small, large):
    s = small if name == "small" else large
    g = s.grid
    clear = clearance_m(g)
    rc = g.cells_from_points(s.start.xy.reshape(1, 2))[0]
    assert g.free[rc[0], rc[1]] and clear[rc[0], rc[1]] >= 0.4
    cspace = clear >= 0.25  # a 0.2 m robot with a 5 cm margin
    labels, _ = ndimage.label(cspace)
    home = labels[rc[0], rc[1]]
    # nearly all of the robot's space is one component: no room is sealed off
    assert np.count_nonzero(labels == home) > 0.99 * np.count_nonzero(cspace)
    for poly in s.people_regions:
        cells = region_cells(g, poly)
        assert cells.any() and not np.any(cells & ~g.free)
        assert np.all(labels[cells & cspace] == home)
        assert poly.distance(Polygon.from_bounds(s.start.x_m, s.start.y_m, s.start.x_m + 1e-6,
                                                 s.start.y_m + 1e-6)) >= 3.0
    # a building: an outer wall all around, some interior walls
    assert g.occupied[0].all() and g.occupied[-1].all() and g.occupied[:, 0].all() and g.occupied[:, -1].all()
    assert 0.05 < g.occupied.mean() < 0.25 and g.unknown.sum() == 0


def test_large_has_a_long_narrow_corridor(large):
    g = large.grid
    clear = clearance_m(g)
    row = g.cells_from_points(np.array([[25.0, 18.5]]))[0, 0]
    cols = np.arange(round(1.0 / 0.05), round(50.5 / 0.05))
    assert g.free[row, cols].all()  # > 30 m of free corridor
    # narrow: the vertical free run through the corridor row is 1.6-2 m at most columns (not at doors)
    free = g.free[row - 60 : row + 60, cols]
    below = np.argmax(~free[60::-1], axis=0)  # free cells from the row downwards
    above = np.argmax(~free[60:], axis=0)
    width_m = (below + above - 1) * g.resolution_m
    assert np.mean((width_m >= 1.6) & (width_m <= 2.0)) > 0.6
    assert clear.max() > 4.0  # and wide open halls


def test_small_has_wide_rooms_and_doors(small):
    clear = clearance_m(small.grid)
    assert clear.max() > 2.5  # wide rooms
    # the corridor door of the south-west room: 1.2 m gap in the wall at y = 9.3
    row = small.grid.cells_from_points(np.array([[4.6, 9.3]]))[0, 0]
    gap = small.grid.free[row, round(3.0 / 0.05) : round(6.0 / 0.05)]
    assert np.count_nonzero(gap) * 0.05 == pytest.approx(1.2)


def test_tool_output_is_deterministic_and_matches_committed_files(tmp_path):
    tool = _tool()
    written = tool.write_all(tmp_path)
    expected = {f"{n}.{e}" for n in ("small", "large") for e in ("yaml", "pgm", "toml")}
    assert {p.name for p in written} == expected
    for p in written:
        assert p.read_bytes() == (DATA_DIR / p.name).read_bytes(), p.name
    assert tool.check(tool.build_small()) == [] and tool.check(tool.build_large()) == []


def test_tool_check_catches_a_sealed_door():
    tool = _tool()
    s = tool.build_small()
    occ = s.grid.occupied.copy()
    wall = slice(round(19.0 / 0.05), round(19.3 / 0.05))  # close the three doors of the east wall
    for y0, y1 in ((9.6, 11.0), (2.5, 3.9), (13.0, 14.4)):
        occ[round(y0 / 0.05) : round(y1 / 0.05), wall] = True
    sealed = tool.BuiltScenario(GridMap("sealed", ~occ, occ, 0.05), s.start, s.regions, 30.0, s.presets)
    problems = tool.check(sealed)
    assert any("cut off" in p for p in problems) and any("not reachable" in p for p in problems)


# -- scenario TOML ------------------------------------------------------------------------
SQUARE = "[[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]"
TOML_OK = """name = "mine"
map = "room.yaml"
visibility_range_m = 12.5
[start]
x_m = 1.0
y_m = 1.0
[obstacles]
non_dense = 3
dense = 7
[[people_regions]]
polygon = [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]
"""


def _room_grid(h: int = 40, w: int = 50, res: float = 0.1) -> GridMap:
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 30] = True
    occ[18:22, 30] = False  # a 0.4 m door
    return GridMap("room", ~occ, occ, res)


@pytest.fixture
def room_dir(tmp_path) -> Path:
    save_ros_map(_room_grid(), tmp_path / "room.yaml")
    (tmp_path / "mine.toml").write_text(TOML_OK)
    return tmp_path


def test_toml_scenario_loads(room_dir):
    s = load_scenario(str(room_dir / "mine.toml"))
    assert s.name == "mine" and s.visibility_range_m == 12.5 and s.start == Pose2D(1.0, 1.0, 0.0)
    assert dict(s.obstacle_presets) == {"non_dense": 3, "dense": 7}
    assert len(s.people_regions) == 1 and s.people_regions[0].area == pytest.approx(1.0)
    assert s.grid.shape == (40, 50)
    with pytest.raises(TypeError):
        s.obstacle_presets["dense"] = 1  # read-only mapping
    with pytest.raises(AttributeError):
        s.name = "x"  # frozen


def test_explicit_start_overrides(room_dir):
    s = load_scenario(room_dir / "mine.toml", start=Pose2D(4.0, 3.0, 1.0))
    assert s.start == Pose2D(4.0, 3.0, 1.0)
    s2 = load_scenario("small", start=Pose2D(27.0, 10.0, -1.0))
    assert s2.start.x_m == 27.0 and s2.grid.shape == (438, 626)
    with pytest.raises(ScenarioError, match="not on a free cell"):
        load_scenario(room_dir / "mine.toml", start=Pose2D(3.05, 1.0, 0.0))  # on the wall column
    with pytest.raises(ScenarioError, match="from a wall"):
        load_scenario(room_dir / "mine.toml", start=Pose2D(0.15, 2.0, 0.0))  # 0.05 m from the wall


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace('name = "mine"\n', ""), "name"),
        (lambda t: t.replace('map = "room.yaml"', "map = 3"), "map"),
        (lambda t: t.replace("visibility_range_m = 12.5", 'visibility_range_m = "far"'), "visibility"),
        (lambda t: t.replace("visibility_range_m = 12.5", "visibility_range_m = -1.0"), "positive"),
        (lambda t: t.replace("visibility_range_m = 12.5", "visibility_range_m = nan"), "finite"),
        (lambda t: t.replace("x_m = 1.0", "x_m = true"), "x_m"),
        (lambda t: t.replace("y_m = 1.0\n", ""), "y_m"),
        (lambda t: t.replace("x_m = 1.0", "x_m = 3.05"), "not on a free cell"),
        (lambda t: t.replace("x_m = 1.0", "x_m = 2.95"), "from a wall"),
        (lambda t: t.replace("x_m = 1.0", "x_m = 99.0"), "outside"),
        (lambda t: t.replace("dense = 7", "dense = -7"), "non-negative"),
        (lambda t: t.replace("dense = 7", "dense = 7.5"), "non-negative"),
        (lambda t: t.replace("non_dense = 3\n", ""), "non_dense"),
        (lambda t: t.replace("[obstacles]", "[obstacle]"), "unknown key"),
        (lambda t: "colour = 1\n" + t, "unknown key"),
        (lambda t: t.replace(SQUARE, "[[2, 2], [3, 3], [3, 2], [2, 3]]"), "valid polygon"),  # bow tie
        (lambda t: t.replace(SQUARE, "[[2, 2], [3, 2]]"), "3"),
        (lambda t: t.replace(SQUARE, "[[2, 2], [3, 2], [3, 3], [2, true]]"), "3"),
        (lambda t: t.replace(SQUARE, "[[2, 2], [4, 2], [4, 3], [2, 3]]"), "off the free space"),
        (lambda t: t.replace(SQUARE, "[[2, 2], [9, 2], [9, 3], [2, 3]]"), "outside the map"),
        (lambda t: t.replace("x_m = 1.0", "x_m = 1.0\nx_m = 2.0"), "valid TOML"),
        (lambda t: t.replace("[start]\n", "start = 5\n[st]\n"), "unknown key"),
    ],
)
def test_toml_errors(room_dir, edit, match):
    (room_dir / "bad.toml").write_text(edit(TOML_OK))
    with pytest.raises(ScenarioError, match=match):
        load_scenario(str(room_dir / "bad.toml"))


def test_missing_files_and_unknown_types(room_dir):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(room_dir / "nope.toml")
    with pytest.raises(ScenarioError, match="neither a built-in"):
        load_scenario(room_dir / "room.pgm")
    with pytest.raises(ScenarioError, match="neither a built-in"):
        load_scenario("medium")
    (room_dir / "m2.toml").write_text(TOML_OK.replace("room.yaml", "gone.yaml"))
    with pytest.raises(MapError, match=r"gone\.yaml"):
        load_scenario(room_dir / "m2.toml")
    with pytest.raises(MapError, match="does not exist"):
        load_scenario(room_dir / "gone.yaml")


# -- plain maps ---------------------------------------------------------------------------
def test_plain_map_start_is_the_room_centre(tmp_path):
    occ = np.ones((23, 23), dtype=bool)
    occ[1:22, 1:22] = False
    save_ros_map(GridMap("sq", ~occ, occ, 0.1), tmp_path / "sq.yaml")
    s = load_scenario(tmp_path / "sq.yaml")
    assert s.start == Pose2D(pytest.approx(1.15), pytest.approx(1.15), 0.0)
    assert s.people_regions == () and s.visibility_range_m == 30.0
    assert dict(s.obstacle_presets) == {"non_dense": 10, "dense": 25} and s.name == "sq"


def test_plain_map_start_trades_clearance_against_centre_distance():
    # a 1 m wide corridor through the centre and a 4 m room at the east end
    occ = np.ones((60, 160), dtype=bool)
    occ[25:35, 1:120] = False  # corridor, rows 25..34 (1 m), clearance <= 0.45 m
    occ[10:50, 120:159] = False  # room 4 m x 3.9 m, clearance up to ~1.9 m, ~5 m from the centre
    g = GridMap("t", ~occ, occ, 0.1)
    p = default_start(g)
    # the room's centre wins: 1.9 - 0.1 * 5.9 > 0.45 - 0
    assert 12.0 < p.x_m < 15.9 and 1.0 < p.y_m < 5.0
    r, c = g.cells_from_points(p.xy.reshape(1, 2))[0]
    assert clearance_m(g)[r, c] > 1.5
    narrow = np.ones((60, 160), dtype=bool)
    narrow[28:32, 1:159] = False  # 0.4 m corridor only: no cell has 0.3 m clearance
    with pytest.raises(ScenarioError, match=r"0\.3 m"):
        default_start(GridMap("n", ~narrow, narrow, 0.1))


needs_shared = pytest.mark.skipif(not (SHARED_MAPS / "depot.yaml").exists(),
                                  reason=f"real maps folder {SHARED_MAPS} is absent")


@needs_shared
@pytest.mark.parametrize("name", ["depot", "tb3_sandbox"])
def test_real_maps_as_plain_scenarios(name):
    s = load_scenario(str(SHARED_MAPS / f"{name}.yaml"))
    rc = s.grid.cells_from_points(s.start.xy.reshape(1, 2))[0]
    assert s.grid.free[rc[0], rc[1]] and clearance_m(s.grid)[rc[0], rc[1]] >= 0.3
    assert s.name == name and s.people_regions == ()


def test_copied_builtin_scenario_loads_relative_map(tmp_path):
    for ext in ("yaml", "pgm", "toml"):
        shutil.copy(DATA_DIR / f"small.{ext}", tmp_path / f"small.{ext}")
    s = load_scenario(str(tmp_path / "small.toml"))
    assert s.grid.shape == (438, 626) and len(s.people_regions) == 3


# -- Scenario directly ----------------------------------------------------------------------
def test_scenario_validation():
    g = _room_grid()
    ok = Scenario("s", g, Pose2D(1.0, 1.0, 0.0), (box(1, 1, 2, 2),), 5.0, {"a": 1})
    assert ok.obstacle_presets["a"] == 1 and isinstance(ok.people_regions, tuple)
    with pytest.raises(ScenarioError, match="visibility"):
        Scenario("s", g, Pose2D(1.0, 1.0, 0.0), (), 0.0, {})
    with pytest.raises(ScenarioError, match="non-negative"):
        Scenario("s", g, Pose2D(1.0, 1.0, 0.0), (), 5.0, {"a": -1})
    with pytest.raises(ScenarioError, match="free cell"):
        Scenario("s", g, Pose2D(0.05, 1.0, 0.0), (), 5.0, {})
    with pytest.raises(ScenarioError, match="Polygon"):
        Scenario("s", g, Pose2D(1.0, 1.0, 0.0), ([(0, 0), (1, 0), (1, 1)],), 5.0, {})
    with pytest.raises(ScenarioError, match="finite"):
        Scenario("s", g, Pose2D(math.nan, 1.0, 0.0), (), 5.0, {})


# -- parse_start ----------------------------------------------------------------------------
def test_parse_start():
    assert parse_start("1,2") == Pose2D(1.0, 2.0, 0.0)
    assert parse_start(" 1.5 , -2, 0.3 ") == Pose2D(1.5, -2.0, 0.3)
    for bad in ["", "1", "a,b", "1,2,3,4", "nan,1", "1,inf", "1,,2", "1_0,2"]:
        with pytest.raises(ScenarioError):
            parse_start(bad)


@given(st.text(max_size=30))
@settings(max_examples=100, deadline=None)
def test_parse_start_fuzz(text):
    try:
        p = parse_start(text)
    except ScenarioError:
        return
    assert all(math.isfinite(v) for v in (p.x_m, p.y_m, p.yaw_rad))


# -- fuzz: only ScenarioError / MapError escape -------------------------------------------
_TOMLISH = st.lists(
    st.sampled_from([
        'name = "x"', 'map = "room.yaml"', "map = 1", "visibility_range_m = 3.0", "visibility_range_m = -1",
        "[start]", "x_m = 1.0", "y_m = 1.0", "x_m = 2.95", "yaw_rad = 0.5", "[obstacles]", "non_dense = 1",
        "dense = 2", "dense = -1", "[[people_regions]]", "polygon = [[2, 2], [3, 2], [3, 3]]",
        "polygon = [[2, 2], [2, 2], [2, 2]]", "polygon = 5", "polygon = [[1]]", "[x]", "= =", '"', "[",
    ]),
    max_size=16,
)


@given(_TOMLISH)
@FUZZ
def test_fuzz_tomlish(room_dir, lines):
    (room_dir / "f.toml").write_text("\n".join(lines) + "\n")
    try:
        s = load_scenario(str(room_dir / "f.toml"))
    except (ScenarioError, MapError):
        return
    assert isinstance(s, Scenario)


@given(st.binary(max_size=200))
@FUZZ
def test_fuzz_random_bytes(room_dir, data):
    (room_dir / "f.toml").write_bytes(data)
    (room_dir / "f.yaml").write_bytes(data)
    for name in ("f.toml", "f.yaml"):
        with contextlib.suppress(ScenarioError, MapError):
            load_scenario(str(room_dir / name))


@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.6))
@settings(max_examples=30, deadline=None)
def test_local_start_clearance_matches_the_full_transform(seed, cap_m):
    from common.maps.scenario import _clearance_at

    rng = np.random.default_rng(seed)
    occ = rng.random((30, 40)) < 0.08
    g = GridMap("r", ~occ, occ, 0.05)
    full = clearance_m(g)
    for r, c in np.argwhere(g.free)[rng.choice(int(g.free.sum()), 20)]:
        local = _clearance_at(g, int(r), int(c), cap_m)
        if full[r, c] <= cap_m:
            assert local == pytest.approx(full[r, c])
        else:
            assert local > cap_m
