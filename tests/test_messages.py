"""Wire messages: bit-exact round trips and strict rejection (common/messages.py)."""

import dataclasses
import json
import math
import struct
import threading

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from common import messages as m
from common.errors import UserInputError

# --------------------------------------------------------------------------- strategies
FIN = st.floats(allow_nan=False, allow_infinity=False)
NONNEG = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
STEP = st.integers(0, 2**63 - 1)
I64 = st.integers(-(2**63), 2**63 - 1)
TEXT = st.text(max_size=20)
N = st.integers(0, 6)


def f64(shape, finite=True, nonneg=False):
    if nonneg:
        el = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
    else:
        el = st.floats(allow_nan=not finite, allow_infinity=not finite)
    return hnp.arrays(np.float64, shape, elements=el)


def i64(shape, nonneg=False):
    return hnp.arrays(np.int64, shape, elements=st.integers(0 if nonneg else -(2**63), 2**63 - 1))


def bools(shape):
    return hnp.arrays(np.bool_, shape)


# float32 ranges with arbitrary bit patterns: every NaN payload, +-inf, subnormals, -0.0
RANGES = hnp.arrays(np.uint32, st.integers(0, 40)).map(lambda a: a.view(np.float32))


@st.composite
def obstacles(draw):
    k = draw(N)
    return m.Obstacles(
        draw(FIN), draw(STEP), draw(i64(k)), draw(f64((k, 2))), draw(f64((k, 2))),
        draw(f64(k, nonneg=True)), draw(bools(k)), draw(bools(k)), draw(f64((draw(N), 2))),
    )


@st.composite
def areas(draw):
    a = draw(st.integers(0, 4))
    return m.DynamicAreas(
        draw(FIN), draw(STEP), draw(i64(a)), draw(bools(a)), draw(f64(a, nonneg=True)),
        draw(i64(a, nonneg=True)), draw(i64(a, nonneg=True)),
        [draw(f64((draw(N), 2))) for _ in range(a)],
        [draw(hnp.arrays(np.int32, (draw(N), 2), elements=st.integers(0, 2**31 - 1))) for _ in range(a)],
    )


@st.composite
def snapshots(draw):
    h, w = draw(st.integers(1, 9)), draw(st.integers(1, 9))
    return m.ObservedSnapshot.from_masks(draw(FIN), draw(STEP), draw(bools((h, w))), draw(bools((h, w))))


@st.composite
def maps(draw):
    h, w = draw(st.integers(1, 9)), draw(st.integers(1, 9))
    free = draw(bools((h, w)))
    occ = draw(bools((h, w))) & ~free
    res = draw(st.floats(min_value=1e-3, max_value=10.0))  # common.grid's bounds
    return m.MapMsg.from_masks(draw(TEXT), res, (draw(FIN), draw(FIN)), draw(FIN), free, occ)


@st.composite
def scans(draw):
    lo = draw(st.floats(min_value=0.0, max_value=1e6))
    hi = lo + draw(st.floats(min_value=1e-3, max_value=1e6))
    return m.Scan(
        draw(FIN), draw(STEP), draw(FIN), draw(FIN), lo, hi, draw(RANGES), draw(FIN), draw(FIN), draw(FIN),
        draw(FIN), draw(FIN), draw(FIN),
    )


STRATEGIES = {
    m.Clock: st.builds(m.Clock, STEP, FIN),
    m.Pose: st.builds(m.Pose, FIN, STEP, FIN, FIN, FIN, FIN, FIN),
    m.Scan: scans(),
    m.Obstacles: obstacles(),
    m.ObstaclePoints: st.builds(m.ObstaclePoints, FIN, STEP, f64(N.map(lambda n: (n, 2)))),
    m.DynamicAreas: areas(),
    m.ObservedDelta: st.builds(
        m.ObservedDelta, FIN, STEP, i64(N, True), i64(N, True), st.integers(0, 10**9), st.integers(0, 10**9)
    ),
    m.ObservedSnapshot: snapshots(),
    m.Goal: st.builds(m.Goal, FIN, STEP, st.booleans(), FIN, FIN, I64, i64(N), TEXT, NONNEG),
    m.Path: st.builds(m.Path, FIN, STEP, f64(st.integers(0, 8).map(lambda n: (n, 2))), st.booleans(), NONNEG),
    m.CmdVel: st.builds(m.CmdVel, FIN, STEP, FIN, FIN),
    m.MissionStatus: st.builds(
        m.MissionStatus, FIN, STEP, st.sampled_from(sorted(m.MISSION_STATES)),
        st.floats(min_value=0.0, max_value=1.0), TEXT, st.booleans(), NONNEG,
    ),
    m.MapMsg: maps(),
    m.MissionConfigMsg: st.builds(
        m.MissionConfigMsg, TEXT, st.dictionaries(TEXT, st.integers() | TEXT, max_size=4).map(json.dumps)
    ),
}
ANY_MESSAGE = st.one_of(*STRATEGIES.values())


def pose(**kw):
    base = {"stamp_s": 1.5, "step": 3, "x_m": 0.1, "y_m": -2.0, "yaw_rad": 0.5, "v_mps": 0.25, "w_rps": -1.0}
    return m.Pose(**{**base, **kw})


def scan():
    return m.Scan(0.0, 0, -math.pi, 0.5, 0.05, 30.0, np.array([1.0, np.inf, np.nan, 2.0], np.float32),
                  0.1, 0.0, 0.0, 1.0, 2.0, 0.5)


def tamper(msg, **changes):
    """The wire bytes of ``msg`` with top-level entries replaced (None deletes)."""
    raw = msgpack.unpackb(m.encode(msg))
    for k, v in changes.items():
        if v is None:
            raw.pop(k, None)
        else:
            raw[k] = v
    return msgpack.packb(raw, use_bin_type=True)


def rejects(data, t, fragment=""):
    with pytest.raises(m.MessageError) as info:
        m.decode(data, t)
    assert fragment in str(info.value)
    return str(info.value)


# --------------------------------------------------------------------------- round trips
def test_message_types_lists_every_message():
    names = [t.__name__ for t in m.message_types()]
    assert names == [
        "Clock", "Pose", "Scan", "Obstacles", "DynamicAreas", "ObservedDelta", "ObservedSnapshot",
        "Goal", "Path", "CmdVel", "MissionStatus", "MapMsg", "MissionConfigMsg", "ObstaclePoints",
    ]
    assert set(STRATEGIES) == set(m.message_types())
    assert issubclass(m.MessageError, UserInputError)


@pytest.mark.parametrize("msg_type", list(STRATEGIES), ids=lambda t: t.__name__)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip_is_bit_exact(msg_type, data):
    msg = data.draw(STRATEGIES[msg_type])
    wire = m.encode(msg)
    back = m.decode(wire, msg_type)
    assert type(back) is msg_type
    assert back == msg
    for f in dataclasses.fields(msg_type):
        a, b = getattr(msg, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        elif isinstance(a, float):
            assert struct.pack("<d", a) == struct.pack("<d", b)
    assert m.encode(back) == wire  # re-encoding gives the same bytes


def test_known_answer_pose_wire_layout():
    wire = m.encode(pose())
    raw = msgpack.unpackb(wire)
    assert raw == {"v": 3, "type": "Pose", "stamp_s": 1.5, "step": 3, "x_m": 0.1, "y_m": -2.0,
                   "yaw_rad": 0.5, "v_mps": 0.25, "w_rps": -1.0}
    assert b"\xcb" + struct.pack(">d", 0.1) in wire  # float64 on the wire, not float32


def test_known_answer_array_wire_layout_and_read_only_views():
    raw = msgpack.unpackb(m.encode(scan()))
    assert raw["ranges_m"]["dtype"] == "<f4" and raw["ranges_m"]["shape"] == [4]
    assert raw["ranges_m"]["data"] == np.array([1.0, np.inf, np.nan, 2.0], "<f4").tobytes()
    back = m.decode(m.encode(scan()), m.Scan)
    assert np.isnan(back.ranges_m[2]) and np.isposinf(back.ranges_m[1])
    assert not back.ranges_m.flags.writeable


def test_equality_is_bitwise():
    assert pose(x_m=0.0) != pose(x_m=-0.0)
    assert pose() == pose()
    assert m.Clock(1, 0.0) != m.CmdVel(0.0, 1, 0.0, 0.0)
    a = np.array([np.nan], np.float32)
    s1 = m.Scan(0.0, 0, 0.0, 0.1, 0.0, 1.0, a, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert s1 == m.Scan(0.0, 0, 0.0, 0.1, 0.0, 1.0, a.copy(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s1.step = 2  # type: ignore[misc]


def test_constructor_coerces_safely_and_refuses_lossy_casts():
    g = m.Goal(0.0, np.int64(2), True, 1, 2, -1, [3, 4], "why", 0)
    assert g.branch.dtype == np.dtype("<i8") and g.x_m == 1.0 and type(g.step) is int
    p = m.Path(0.0, 0, np.zeros((3, 2), np.float32), False, 1.0)
    assert p.points_xy.dtype == np.dtype("<f8")
    big_endian = m.Path(0.0, 0, np.ones((1, 2), ">f8"), False, 1.0)
    assert big_endian.points_xy.dtype == np.dtype("<f8") and big_endian.points_xy[0, 0] == 1.0
    with pytest.raises(m.MessageError, match="int64"):
        m.Goal(0.0, 0, True, 1.0, 2.0, -1, np.array([1.5]), "", 0.0)
    with pytest.raises(m.MessageError, match="integer"):
        m.Clock(True, 0.0)
    with pytest.raises(m.MessageError, match="float"):
        m.Clock(0, "1.0")


def test_masks_round_trip_through_packed_bits():
    obs = np.zeros((3, 5), bool)
    obs[0, 0] = obs[2, 4] = True
    snap = m.decode(m.encode(m.ObservedSnapshot.from_masks(0.0, 1, obs, ~obs)), m.ObservedSnapshot)
    assert snap.shape == (3, 5) and len(snap.observed_bits) == 2
    assert np.array_equal(snap.observed_mask(), obs) and np.array_equal(snap.discarded_mask(), ~obs)
    free = np.eye(3, dtype=bool)
    mp = m.decode(m.encode(m.MapMsg.from_masks("x", 0.05, (1.0, 2.0), 0.1, free, ~free)), m.MapMsg)
    assert np.array_equal(mp.free_mask(), free) and np.array_equal(mp.occupied_mask(), ~free)
    assert (mp.origin_x_m, mp.origin_y_m, mp.resolution_m) == (1.0, 2.0, 0.05)


# --------------------------------------------------------------------------- strict rejection
@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=200), t=st.sampled_from(m.message_types()))
def test_random_bytes_only_raise_message_error(data, t):
    try:
        out = m.decode(data, t)
    except m.MessageError:
        return
    assert type(out) is t  # vanishingly rare, but a valid message is a valid answer


MSGPACK_OBJ = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(obj=MSGPACK_OBJ, t=st.sampled_from(m.message_types()))
def test_random_msgpack_objects_are_rejected(obj, t):
    rejects(msgpack.packb(obj, use_bin_type=True), t)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=ANY_MESSAGE, data=st.data())
def test_truncated_payloads_are_rejected(msg, data):
    wire = m.encode(msg)
    cut = data.draw(st.integers(0, len(wire) - 1))
    rejects(wire[:cut], type(msg))
    rejects(wire + b"\x00", type(msg), "msgpack")  # trailing bytes too


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=ANY_MESSAGE, data=st.data())
def test_replacing_any_field_with_a_wrong_value_is_rejected(msg, data):
    specs = {s.name: s for s in type(msg)._specs}
    name = data.draw(st.sampled_from(sorted(specs)))
    kind = specs[name].kind
    wrong = {
        "float": st.sampled_from([None, "1.0", 1, True, [1.0], math.nan, math.inf, -math.inf]),
        "int": st.sampled_from([None, 1.0, "1", True, [1], 2**64 - 1]),
        "bool": st.sampled_from([None, 1, 0, "true", 1.0]),
        "str": st.sampled_from([None, 1, b"bytes", ["a"]]),
        "shape2": st.sampled_from([None, [1], [1, 2, 3], [1.0, 2.0], "12", [True, 1]]),
        "array": st.sampled_from([None, 1, b"raw", [1, 2], {"dtype": "<f8", "shape": [1]}]),
        "arrlist": st.sampled_from([None, 1, b"raw", {"a": 1}, [1]]),
    }[kind]
    rejects(tamper(msg, **{name: data.draw(wrong)}), type(msg))  # None deletes the field


@pytest.mark.parametrize("version", [0, 2, 4, "3", 3.0, True, None])
def test_wrong_or_missing_version_is_rejected(version):
    assert m.SCHEMA_VERSION == 3
    err = rejects(tamper(pose(), v=version), m.Pose, "schema version")
    assert "expected 3" in err


def test_wrong_type_tag_missing_and_extra_fields_are_rejected():
    rejects(m.encode(pose()), m.CmdVel, "type tag 'Pose', expected 'CmdVel'")
    rejects(tamper(pose(), type=None), m.Pose, "type tag None")
    rejects(tamper(pose(), x_m=None), m.Pose, "missing fields ['x_m']")
    rejects(tamper(pose(), z_m=1.0), m.Pose, "extra fields ['z_m']")
    rejects(msgpack.packb([1, 2]), m.Pose, "must be a msgpack map")
    rejects(b"\xc1", m.Pose, "not valid msgpack")
    rejects(b"", m.Pose, "not valid msgpack")
    with pytest.raises(m.MessageError, match="not a message type"):
        m.decode(m.encode(pose()), dict)  # type: ignore[arg-type]
    with pytest.raises(m.MessageError, match="not a message type"):
        m.encode({"v": 1})  # type: ignore[arg-type]
    with pytest.raises(m.MessageError, match="must be bytes"):
        m.decode("text", m.Pose)  # type: ignore[arg-type]


def test_duplicate_keys_are_rejected():
    body = m.encode(m.Clock(1, 2.0))
    dup = b"\x85" + body[1:] + msgpack.packb("step") + msgpack.packb(7)  # fixmap of 4 -> 5 entries
    assert body[0] == 0x84
    rejects(dup, m.Clock, "repeats a key")


def test_non_finite_scalars_and_arrays_are_rejected():
    rejects(tamper(pose(), yaw_rad=math.nan), m.Pose, "Pose.yaw_rad must be a finite float")
    rejects(tamper(pose(), v_mps=math.inf), m.Pose, "finite")
    with pytest.raises(m.MessageError, match="finite"):
        pose(x_m=math.nan)
    path = m.Path(0.0, 0, np.zeros((2, 2)), True, 1.0)
    raw = msgpack.unpackb(m.encode(path))
    raw["points_xy"]["data"] = np.array([[0.0, np.nan], [1.0, 1.0]]).tobytes()
    rejects(msgpack.packb(raw), m.Path, "Path.points_xy must contain only finite values")
    m.decode(m.encode(scan()), m.Scan)  # NaN / inf ranges are legal readings


def test_decoding_keeps_every_check_the_constructor_makes():
    # decode builds messages without running __post_init__ again: the wire checks must cover it
    rejects(tamper(m.Clock(1, 2.0), step=2**64 - 1), m.Clock, "must fit in 64 bits")
    rejects(tamper(m.Clock(1, 2.0), step=-3), m.Clock, "step must be non-negative")
    status = m.MissionStatus(0.0, 0, "running", 0.5, "")
    rejects(tamper(status, monitored_ratio=1.5), m.MissionStatus, "must be in [0, 1]")
    rejects(tamper(status, state="flying"), m.MissionStatus, "must be one of")
    snap = m.decode(m.encode(status), m.MissionStatus)
    assert snap == status and type(snap.monitored_ratio) is float
    ob = m.Obstacles(0.0, 0, [1, 2], [[0.0, 0.0]] * 2, [[0.0, 0.0]] * 2, [0.1] * 2, [True] * 2,
                     [True] * 2, np.zeros((0, 2)))
    short = _array_wire(ob, "radii_m", shape=[1], data=np.array([0.1]).tobytes())
    rejects(short, m.Obstacles, "must have equal lengths")


def _array_wire(msg, field, **changes):
    raw = msgpack.unpackb(m.encode(msg))
    raw[field].update(changes)
    return msgpack.packb(raw, use_bin_type=True)


def test_arrays_with_wrong_dtype_shape_or_length_are_rejected():
    s = scan()
    data = np.zeros(4, "<f8").tobytes()
    rejects(_array_wire(s, "ranges_m", dtype="<f8", data=data), m.Scan, "must have dtype '<f4'")
    rejects(_array_wire(s, "ranges_m", dtype=">f4"), m.Scan, "not one of the allowed")
    rejects(_array_wire(s, "ranges_m", dtype="|O"), m.Scan, "not one of the allowed")
    rejects(_array_wire(s, "ranges_m", shape=[2, 2]), m.Scan, "1 dimension")
    rejects(_array_wire(s, "ranges_m", shape=[5]), m.Scan, "expected 20")
    rejects(_array_wire(s, "ranges_m", shape=[-4]), m.Scan, "non-negative")
    rejects(_array_wire(s, "ranges_m", data="text"), m.Scan, "must be bytes")
    rejects(_array_wire(s, "ranges_m", extra=1), m.Scan, "exactly the keys")
    path = m.Path(0.0, 0, np.zeros((2, 2)), True, 1.0)
    rejects(_array_wire(path, "points_xy", shape=[1, 4]), m.Path, "size 2 on axis 1")
    ob = m.Obstacles(0.0, 0, [1], [[0.0, 0.0]], [[0.0, 0.0]], [0.1], [True], [True], np.zeros((0, 2)))
    rejects(_array_wire(ob, "visible", data=b"\x02"), m.Obstacles, "only bytes 0 and 1")
    rejects(_array_wire(ob, "radii_m", data=np.array([-1.0]).tobytes()), m.Obstacles, "non-negative")


def test_sizes_over_the_limits_are_rejected_before_allocation():
    rejects(_array_wire(scan(), "ranges_m", shape=[10**7 + 1]), m.Scan, "more than the limit")
    path = m.Path(0.0, 0, np.zeros((1, 2)), True, 1.0)
    rejects(_array_wire(path, "points_xy", shape=[2**62, 2]), m.Path, "more than the limit")
    rejects(b"\x00" * (m.MAX_MESSAGE_BYTES + 1), m.Clock, "more than the limit")
    snap = m.ObservedSnapshot.from_masks(0.0, 0, np.zeros((2, 2), bool), np.zeros((2, 2), bool))
    rejects(tamper(snap, shape=[10**5, 10**5]), m.ObservedSnapshot, "cells")


def test_counts_over_the_per_type_bounds_are_rejected():
    """Issue 18 row 4: within the byte limit but huge in count (a 10 M-range scan kept perception
    busy 11 s; 100 k dynamic areas the planner 24.5 s; 5 M obstacle points the follower 13 s)."""
    big = m.MAX_SCAN_BEAMS + 1
    with pytest.raises(m.MessageError, match="more than the limit"):
        m.Scan(0.0, 0, 0.0, 0.1, 0.0, 1.0, np.zeros(big, np.float32), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    s = scan()
    wire = msgpack.unpackb(m.encode(s), raw=False)
    wire["ranges_m"] = {"dtype": "<f4", "shape": [big], "data": bytes(4 * big)}
    rejects(msgpack.packb(wire, use_bin_type=True), m.Scan, "more than the limit")
    pts = np.zeros((m.MAX_POINTS + 1, 2))
    with pytest.raises(m.MessageError, match="more than the limit"):
        m.ObstaclePoints(0.0, 0, pts)
    with pytest.raises(m.MessageError, match="more than the limit"):
        m.Obstacles(0.0, 0, [], np.zeros((0, 2)), np.zeros((0, 2)), [], [], [], pts)
    a = m.MAX_AREAS + 1
    with pytest.raises(m.MessageError, match="more than the limit"):
        m.DynamicAreas(0.0, 0, np.arange(a), np.zeros(a, bool), np.zeros(a), np.zeros(a, np.int64),
                       np.zeros(a, np.int64), [np.zeros((3, 2))] * a, [np.zeros((0, 2), np.int32)] * a)
    with pytest.raises(m.MessageError, match="more than the limit"):
        m.Path(0.0, 0, np.zeros((m.MAX_PATH_POINTS + 1, 2)), True, 1.0)
    assert m.MAX_SCAN_BEAMS >= 720 * 4  # the simulator's 720 beams and real 2-D lidars fit


def test_cross_field_rules_are_enforced():
    with pytest.raises(m.MessageError, match="equal lengths"):
        m.Obstacles(0.0, 0, [1, 2], [[0.0, 0.0]], [[0.0, 0.0]], [0.1], [True], [True], np.zeros((0, 2)))
    with pytest.raises(m.MessageError, match="equal lengths"):
        m.DynamicAreas(0.0, 0, [1], [True], [0.5], [1], [4], [], [])
    with pytest.raises(m.MessageError, match="state"):
        m.MissionStatus(0.0, 0, "flying", 0.5, "")
    with pytest.raises(m.MessageError, match=r"\[0, 1\]"):
        m.MissionStatus(0.0, 0, "running", 1.5, "")
    with pytest.raises(m.MessageError, match="both free and occupied"):
        m.MapMsg.from_masks("x", 0.05, (0.0, 0.0), 0.0, np.ones((2, 2), bool), np.eye(2, dtype=bool))
    with pytest.raises(m.MessageError, match="must lie in"):
        m.MapMsg.from_masks("x", 0.0, (0.0, 0.0), 0.0, np.ones((2, 2), bool), np.zeros((2, 2), bool))
    with pytest.raises(m.MessageError, match="packed bytes"):
        m.ObservedSnapshot(0.0, 0, (4, 4), np.zeros(1, np.uint8), np.zeros(2, np.uint8))
    with pytest.raises(m.MessageError, match="0 <= min < max"):
        m.Scan(0.0, 0, 0.0, 0.1, 5.0, 1.0, np.zeros(3, np.float32), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(m.MessageError, match="step must be non-negative"):
        m.Clock(-1, 0.0)
    with pytest.raises(m.MessageError, match="JSON"):
        m.MissionConfigMsg("id", "{not json")
    with pytest.raises(m.MessageError, match="t_wait_s"):
        m.Goal(0.0, 0, False, 0.0, 0.0, -1, [], "", -1.0)
    rejects(tamper(m.MissionStatus(0.0, 0, "running", 0.5, ""), state="flying"), m.MissionStatus, "state")


# --------------------------------------------------------------------------- counter
def test_message_counter_counts_per_key_with_last_error():
    c = m.MessageCounter()
    assert c.get("k") == m.CounterEntry(0, 0, None)

    def work():
        for _ in range(500):
            c.accept("a")
        c.reject("b", "bad one")

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert c.accepted("a") == 2000 and c.rejected("a") == 0
    assert c.rejected("b") == 4 and c.last_error("b") == "bad one"
    assert c.reject("b", "worse") == 5 and c.last_error("b") == "worse"
    assert set(c.snapshot()) == {"a", "b"}
