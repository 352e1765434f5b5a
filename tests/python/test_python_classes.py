"""The harness's own message classes (generated from the .msg files for Cyclone DDS) are wire-exact
too, and the project's copies of standard interfaces match ROS 2 Jazzy's definitions."""

from __future__ import annotations

import pytest

from harness import msgs
from harness.rosbags_bridge import RosbagsSerializer
from harness.values import ValueGenerator

VALUES_PER_TYPE = 25


@pytest.fixture(scope="module")
def rb():
    return RosbagsSerializer(msgs.definitions)


def test_standard_interfaces_match_jazzy(rb):
    """Every type the project did not invent has the fields, in order, that ROS 2 Jazzy gives it."""
    mismatched = []
    for name in msgs.definitions:
        if name in rb.registered_from_project:
            continue
        ours = [f.name for f in msgs.definitions[name].fields]
        if ours != rb.field_names(name):
            mismatched.append(f"{name}: ours {ours}, Jazzy {rb.field_names(name)}")
    assert not mismatched, "\n".join(mismatched)
    # The check is not vacuous: most types come from the Jazzy store.
    assert len(msgs.definitions) - len(rb.registered_from_project) > 30


def test_cyclone_classes_serialize_like_rosbags(rb):
    gen = ValueGenerator(msgs.definitions, seed=7)
    for name in msgs.definitions:
        for _ in range(VALUES_PER_TYPE):
            value = gen.value(name)
            ours = msgs.to_cdr(msgs.from_dict(name, value))
            assert ours == rb.serialize(name, value), name
            assert msgs.to_dict(msgs.from_cdr(name, ours)) == value, name


def test_type_names_and_constants():
    assert msgs.get("geometry_msgs/Pose").__idl_typename__ == "geometry_msgs::msg::dds_::Pose_"
    assert msgs.canonical_type_name("unitree_hg::msg::dds_::LowCmd_") == "unitree_hg/msg/LowCmd"
    assert msgs.get("std_srvs/srv/Trigger_Request").__idl_typename__ == "std_srvs::srv::dds_::Trigger_Request_"
    assert msgs.get("head_msgs/action/Deliver_FeedbackMessage").__idl_typename__ == \
        "head_msgs::action::dds_::Deliver_FeedbackMessage_"
    assert msgs.types["head_msgs/msg/DeliveryStatus"].PHASE_STOPPED == 6
    assert msgs.types["geometry_msgs/msg/Quaternion"]().w == 1.0
    with pytest.raises(KeyError, match="no_such"):
        msgs.get("no_such/msg/Type")


def test_from_dict_names_the_bad_field():
    with pytest.raises(TypeError, match=r"position\.x"):
        msgs.from_dict("geometry_msgs/msg/Pose", {"position": {"x": "one"}})
    with pytest.raises(KeyError, match="positon"):
        msgs.from_dict("geometry_msgs/msg/Pose", {"positon": {}})
    with pytest.raises(ValueError, match=r"motor_cmd: expected 35"):
        msgs.from_dict("unitree_hg/msg/LowCmd", {"motor_cmd": [{}]})
    with pytest.raises(ValueError, match=r"source: 256 is out of range for uint8"):
        msgs.from_dict("head_msgs/msg/HandEyeTargets", {"source": 256})
