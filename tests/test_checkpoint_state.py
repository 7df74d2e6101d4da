"""Snapshots from explicit per-stage state (issue 20): state() -> msgpack -> restore -> the same steps.

Every stage a service snapshots gives a versioned dict of plain values and numpy arrays
(`common.state_codec`); the snapshot file stores that dict as msgpack, signed. These tests take the
four services' states in the middle of a mission, send them through the bytes of a snapshot, restore
them into stages a new set-up built, and check that every later step is the uninterrupted one, for
every strategy and both followers; and that a pickle, an unknown version or a wrong dtype or shape
is refused with one line.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from common import state_codec as sc
from common.errors import UserInputError
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionStage
from common.mission.planner_stage import PlannerStage
from common.mission.setup import prepare_mission
from common.mission.sim_side import SimulationSide
from services.follower.service import FollowerState
from services.perception.service import PerceptionState
from services.planner.service import PlannerState, _Trace
from services.runtime import checkpoint
from services.runtime.checkpoint import StateConfig, StateStore, fingerprint, resume
from services.simulator.service import SimulatorState

SERVICES = ("perception", "planner", "follower", "simulator")


def _fresh(setup) -> dict:
    cfg = setup.cfg
    return {
        "perception": PerceptionState(PerceptionStage(setup.plan, setup.target, setup.perception_config())),
        "planner": PlannerState(
            PlannerStage(setup.plan, setup.target, cfg, visibility_range_m=setup.visibility_range_m), _Trace()
        ),
        "follower": FollowerState(FollowerStage(setup.plan, robot=cfg.robot, follower=cfg.follower,
                                                dt_s=cfg.dt_s, safety_layer=cfg.safety_layer)),
        "simulator": SimulatorState(SimulationSide(setup)),
    }


def _step(states: dict, *, preview: bool) -> tuple[int, tuple]:
    """One lockstep step as the four services make it (with the simulator's and the follower's
    look-ahead when ``preview``: their copies must not disturb the state either)."""
    sim = states["simulator"]
    s = sim.side.sense()
    k = s.pose.step
    p = states["perception"].step(k, s.scan, None)
    pm = {"pose": s.pose, "obstacles": p.obstacles, "areas": p.areas, "observed": p.observed}
    q = states["planner"].step(k, pm, None)
    fm = {"pose": s.pose, "path": q.path, "points": p.points, "people": p.obstacles}
    ahead = None
    if preview:
        stage = states["follower"].stage
        cmd, token = stage.preview(s.pose, p.points, p.obstacles)
        ahead = sim.side.preview(cmd)
        c = states["follower"].step(k, fm, (k, cmd, token))
    else:
        c = states["follower"].step(k, fm)
    sim.step(c, q.status, [(k, 1.0)], ahead)
    untimed = dataclasses.replace(q.status, planning_ms=0.0)  # the planning time is a measurement
    return k, (p.obstacles, p.areas, p.observed, q.goal, untimed, q.path.points_xy.tobytes(), c)


CASES = [
    dict(strategy="mada", follower="paper"),
    dict(strategy="greedy", follower="dwa"),
    dict(strategy="madp", follower="paper", crowd="reactive"),
    dict(strategy="cbdb", follower="paper", fmm_corridor=True),
    dict(strategy="mada-sfmm", follower="dwa", safety_layer=False),
    dict(strategy="m-sfmm", follower="paper"),
    dict(strategy="dd", follower="dwa", memory_mode="forget_all"),
]


@pytest.mark.parametrize("case", CASES, ids=[c["strategy"] for c in CASES])
def test_each_stage_state_through_msgpack_continues_exactly(case):
    cfg = MissionConfig(map="small", seed=0, obstacles=25, max_time_s=5.0, **case)
    setup = prepare_mission(cfg)
    states = _fresh(setup)
    cut, ref, saved = 25, {}, None  # after a step whose preview was adopted: the sensing ahead is kept
    while states["simulator"].side.end_reason is None:
        k, outs = _step(states, preview=k_odd(states))
        ref[k] = outs
        if k == cut:
            saved = {name: sc.pack(states[name].state()) for name in SERVICES}
    assert saved is not None and any(o[0].visible.any() for kk, o in ref.items() if kk > cut)
    again = _fresh(prepare_mission(cfg))  # a new process builds its own set-up
    for name in SERVICES:
        again[name].restore(sc.unpack(saved[name]))
        assert sc.pack(again[name].state()) == saved[name], f"{name}: the restored state differs"
    assert again["perception"].cache[cut].obstacles == ref[cut][0]
    n = 0
    while again["simulator"].side.end_reason is None:
        k, outs = _step(again, preview=k_odd(again))
        assert outs == ref[k], f"step {k} differs after restoring the states of step {cut}"
        n += 1
    assert n == len(ref) - cut - 1
    a, b = again["planner"].trace, states["planner"].trace
    assert a.poses == b.poses and len(a.people) == len(b.people)


def k_odd(states) -> bool:
    return states["simulator"].side.step % 2 == 1


# -- the codec ------------------------------------------------------------------------------------
_DTYPES = [np.bool_, np.uint8, np.int8, np.int16, np.uint16, np.int32, np.uint32, np.int64, np.uint64,
           np.float32, np.float64]
_arrays = st.sampled_from(_DTYPES).flatmap(
    lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
_plain = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats(allow_nan=False)
    | st.text(max_size=8) | st.binary(max_size=8) | _arrays,
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
    max_leaves=12,
)


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    return type(a) is type(b) and (a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)))


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.text(max_size=6), _plain, max_size=5))
def test_plain_data_and_arrays_round_trip_exactly(state):
    assert _same(sc.unpack(sc.pack(state)), state)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_any_bytes_unpack_to_a_map_or_a_state_error(data):
    try:
        out = sc.unpack(data)
    except sc.StateError:
        return
    assert isinstance(out, dict)


def _ext(dtype: str, shape: list, raw: bytes) -> bytes:
    import msgpack

    ext = msgpack.ExtType(1, msgpack.packb([dtype, shape, raw], use_bin_type=True))
    return msgpack.packb({"a": ext}, use_bin_type=True)


@pytest.mark.parametrize("dtype,shape,raw,why", [
    ("|O", [1], b"\0" * 8, "dtype '|O'"),
    ("<U2", [1], b"\0" * 8, "dtype '<U2'"),
    (">f8", [1], b"\0" * 8, "dtype '>f8'"),
    ("<f8", [3], b"\0" * 8, "with 8 bytes"),
    ("<f8", [-1], b"", "bad shape"),
])
def test_an_array_of_a_dtype_not_listed_or_the_wrong_size_is_refused(dtype, shape, raw, why):
    with pytest.raises(sc.StateError, match=why):
        sc.unpack(_ext(dtype, shape, raw))
    with pytest.raises(sc.StateError, match="cannot be stored"):
        sc.pack({"a": np.array(["x"], dtype=object)})


# -- snapshot files ---------------------------------------------------------------------------------
class _Payload:
    """A pickle that runs code when it is loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "the snapshot ran code"))


@pytest.fixture(scope="module")
def follower_setup():
    return prepare_mission(MissionConfig(map="small", seed=1, max_time_s=1.0))


def _store(root: Path, setup, service: str = "follower") -> StateStore:
    return StateStore(StateConfig(root), "m", service, fingerprint=fingerprint(setup.cfg.to_json()))


def _write_signed(store: StateStore, body: bytes, *, step: int = 3, fmt: int = checkpoint.SNAP_FORMAT):
    """A snapshot file as the store writes it, signed with its key (an attacker who has the key)."""
    import msgpack

    head = msgpack.packb({"header": store._header, "step": step, "snapshot_format": fmt}, use_bin_type=True)
    prefix = checkpoint._SNAP_MAGIC + checkpoint._LEN.pack(len(head)) + head
    store.snap_path.write_bytes(prefix + checkpoint._mac(store._key, prefix + body) + body)


def _refusal(store_factory, match: str) -> str:
    with pytest.raises(UserInputError, match=match) as err:
        fresh = FollowerState(FollowerStage(store_factory.setup.plan, robot=store_factory.setup.cfg.robot,
                                            follower="paper", dt_s=0.1))
        resume(store_factory(), fresh, lambda _line: None)
    line = str(err.value)
    assert "\n" not in line and "delete" in line
    return line


class _Factory:
    def __init__(self, root: Path, setup) -> None:
        self.root, self.setup = root, setup

    def __call__(self) -> StateStore:
        return _store(self.root, self.setup)


def test_a_signed_pickle_an_old_format_or_a_bad_state_is_refused_with_one_line(tmp_path, follower_setup):
    marker = tmp_path / "pwned"
    make = _Factory(tmp_path / "state", follower_setup)
    store = make()
    assert store.load() is None
    store.snapshot(0, {"v": 1})
    store.close()
    # a pickle signed with the key: never unpickled, refused as not msgpack
    _write_signed(store, pickle.dumps(_Payload(marker)))
    assert "not a msgpack state" in _refusal(make, "cannot read the snapshot")
    # a format-2 snapshot (the pickle of the previous version): refused, saying what to do
    data = store.snap_path.read_bytes()
    store.snap_path.write_bytes(b"MADASNP2" + data[8:])
    assert "format 2" in _refusal(make, "no longer reads; delete the state folder")
    # a snapshot header of another format
    _write_signed(store, sc.pack({"v": 1}), fmt=2)
    _refusal(make, "is not a mada snapshot of format 3")
    assert not marker.exists()
    fresh = FollowerState(FollowerStage(follower_setup.plan, robot=follower_setup.cfg.robot, follower="paper",
                                        dt_s=0.1))
    good = fresh.state()
    # an unknown version, a field of the wrong dtype, of the wrong shape, a missing field
    bad = [
        ({**good, "v": 99}, "state version 99, this code reads version 1"),
        ({**good, "stage": {**good["stage"], "v": 7}}, r"follower_stage: state version 7"),
        ({**good, "stage": {**good["stage"], "path_xy": np.zeros((3, 2), np.float32)}},
         "expected dtype float64"),
        ({**good, "stage": {**good["stage"], "path_xy": np.zeros((3, 3))}}, r"expected shape \(\*, 2\)"),
        ({**good, "stage": {**good["stage"], "follower": "dwa"}}, "a state of the 'dwa' follower"),
        ({k: v for k, v in good.items() if k != "cache"}, "cache: missing"),
        ({**good, "cache": [[1, b"garbage"]]}, "the stored output of step 1 is not valid"),
    ]
    for state, why in bad:
        _write_signed(store, sc.pack(state))
        _refusal(make, why)


def test_the_planner_and_perception_refuse_maps_of_another_grid(follower_setup):
    setup = follower_setup
    per = PerceptionState(PerceptionStage(setup.plan, setup.target, setup.perception_config()))
    state = per.state()
    h, w = setup.target.shape
    state["stage"]["observed"]["observed"] = np.zeros((h, w + 1), dtype=bool)
    with pytest.raises(sc.StateError, match=r"perception_stage.observed.observed: expected shape"):
        per.restore(sc.unpack(sc.pack(state)))
    pl = PlannerState(PlannerStage(setup.plan, setup.target, setup.cfg, visibility_range_m=3.0), None)
    state = pl.state()
    state["stage"]["strategy"]["name"] = "greedy"
    with pytest.raises(sc.StateError, match="a state of 'greedy', this planner runs 'mada'"):
        pl.restore(sc.unpack(sc.pack(state)))
    sim = SimulatorState(SimulationSide(setup))
    state = sim.state()
    state["side"]["sim"]["rng"]["state"] = "not a number"
    with pytest.raises(sc.StateError, match=r"simulator\.rng"):
        sim.restore(sc.unpack(sc.pack(state)))


def test_a_simulator_on_a_snapshot_of_an_unknown_version_exits_with_one_line(tmp_path):
    from common.mission.setup import resolve_config, setup_from_grid
    from services.commands.cli import build_parser
    from services.runtime.mission_options import mission_config_from_args

    resolved, scenario = resolve_config(mission_config_from_args(build_parser().parse_args(
        ["mission", "--max-time", "1"])))
    setup = setup_from_grid(resolved, scenario.grid, scenario=scenario)
    store = StateStore(StateConfig(tmp_path / "state"), "m1", "simulator",
                       fingerprint=fingerprint(setup.cfg.to_json()))
    store.load()
    store.snapshot(2, {"v": 99, "side": {}})
    store.close()
    proc = subprocess.run(
        [sys.executable, "-m", "services.simulator", "--robot", f"t-badsnap-{os.getpid()}", "--no-rrd",
         "--state-dir", str(tmp_path / "state"), "--max-time", "1", "--mission-id", "m1",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=90,
    )
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert proc.returncode == 2, proc.stderr
    assert len(errors) == 1 and "state version 99" in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.lists(st.integers(0, 47), max_size=12)), max_size=8))
def test_an_observed_map_restored_from_its_state_has_the_same_cells_and_counts(ops):
    from common.grid import GridMap
    from common.perception.visibility import ObservedMap

    occupied = np.zeros((6, 8), dtype=bool)
    occupied[0, :] = True
    grid = GridMap(name="t", free=~occupied, occupied=occupied, resolution_m=0.1)
    target = grid.free.copy()
    a = ObservedMap(grid, target)
    for observe, cells in ops:
        if observe:
            a.mark_observed(np.array(cells, dtype=np.int64))
        else:
            mask = np.zeros(target.size, dtype=bool)
            mask[cells] = True
            a.discard(mask.reshape(target.shape))
    b = ObservedMap(grid, target)
    b.restore(sc.unpack(sc.pack({"m": a.state()}))["m"])
    assert (b.observed_count, b.target_count) == (a.observed_count, a.target_count)
    for name in ("observed", "discarded", "remaining"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    more = np.arange(0, 48, 5, dtype=np.int64)
    assert a.mark_observed(more) == b.mark_observed(more)
