"""Key expressions: one robot namespace per mission, validated names (common/keys.py)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.errors import ConfigError
from common.keys import Keys

TOPICS = ("scan", "pose", "clock", "obstacles", "dynamic_areas", "observed", "observed_snapshot", "goal",
          "path", "cmd_vel", "mission_status", "map", "mission_config")
NAME = st.text(alphabet="abcXYZ019_-", min_size=1, max_size=64)


def test_known_keys_of_one_robot():
    k = Keys("r1")
    assert k.scan == "mada/r1/scan"
    assert k.cmd_vel == "mada/r1/cmd_vel"
    assert k.observed_snapshot == "mada/r1/observed_snapshot"
    assert k.mission_config == "mada/r1/mission_config"
    assert k.liveliness("planner") == "mada/r1/alive/planner"
    assert k.liveliness_all == "mada/r1/alive/*"
    assert k.all == "mada/r1/**" and k.root == "mada/r1"
    assert [getattr(k, t) for t in TOPICS] == [f"mada/r1/{t}" for t in TOPICS]


def test_namespaces_isolate():
    a, b = Keys("r1"), Keys("r2")
    assert a.scan != b.scan and b.scan == "mada/r2/scan"
    assert not set(getattr(a, t) for t in TOPICS) & set(getattr(b, t) for t in TOPICS)
    assert a.service_from_liveliness(b.liveliness("x")) is None
    assert a.service_from_liveliness(a.liveliness("x")) == "x"
    assert a.service_from_liveliness("mada/r1/alive/x/y") is None


@pytest.mark.parametrize("bad", ["", "a/b", "r*", "$x", "a?", "#", "a b", "ü", "x" * 65, None, 3, "**"])
def test_invalid_robot_names_are_rejected(bad):
    with pytest.raises(ConfigError, match="robot namespace"):
        Keys(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "x$"])
def test_invalid_service_names_are_rejected(bad):
    with pytest.raises(ConfigError, match="service name"):
        Keys("r1").liveliness(bad)


@given(robot=NAME, other=NAME, service=NAME)
def test_every_key_is_under_its_own_namespace(robot, other, service):
    k = Keys(robot)
    keys = [getattr(k, t) for t in TOPICS] + [k.liveliness(service)]
    assert all(key.startswith(f"mada/{robot}/") for key in keys)
    assert all(key.count("/") == (3 if "/alive/" in key else 2) for key in keys)
    assert len(set(keys)) == len(keys)
    if other != robot:
        assert not set(keys) & {getattr(Keys(other), t) for t in TOPICS}
    assert k.service_from_liveliness(k.liveliness(service)) == service


def test_each_key_is_bound_to_one_message_type_and_the_docs_table_agrees():
    """`KEY_TYPES` is the one binding of keys to message types; docs/architecture.md's key table
    names the same type for every key."""
    import re
    from pathlib import Path

    from common import messages as m
    from common.keys import KEY_TYPES

    k = Keys("r1")
    assert set(TOPICS) <= set(KEY_TYPES)
    assert all(k.type_of(getattr(k, leaf)) is t for leaf, t in KEY_TYPES.items())
    assert set(KEY_TYPES.values()) == set(m.message_types())  # every message type travels on some key
    assert k.type_of(k.liveliness("planner")) is None and k.type_of(Keys("r2").scan) is None
    doc = (Path(__file__).resolve().parents[1] / "docs" / "architecture.md").read_text()
    rows = dict(re.findall(r"^\| `([a-z_]+)` \| (\w+)", doc, flags=re.M))
    assert {leaf: t.__name__ for leaf, t in KEY_TYPES.items()} == rows


def test_the_runtime_refuses_a_type_the_key_is_not_bound_to():
    from common import messages as m
    from services.runtime import Node

    node = Node("probe", Keys("r1"), announce=False)  # not opened: the check comes first
    with pytest.raises(ConfigError, match="carries Pose"):
        node.latest(Keys("r1").pose, m.Clock)
    assert node._bound(Keys("r1").pose, None) is m.Pose
