"""The harness's own DDS client: topic names, QoS presets, services, in a private network namespace."""

from __future__ import annotations

import struct
import time

import pytest

from harness import dds, msgs
from harness.dds import Client, ros_topic_to_dds
from harness.qos import QosProfile


def test_ros_names_map_to_dds_names():
    assert ros_topic_to_dds("/chatter") == "rt/chatter"
    assert ros_topic_to_dds("ns/image_raw") == "rt/ns/image_raw"
    with pytest.raises(ValueError):
        ros_topic_to_dds("/")


def test_service_wire_form_is_header_then_request():
    """rmw_cyclonedds puts {uint64 guid; int64 seq} before the request, in one CDR stream."""
    req = msgs.from_dict("std_srvs/srv/SetBool_Request", {"data": True})
    wrapper = dds._wrapper_class(type(req), "std_srvs::srv::dds_::SetBool_Request_", "w")
    data = msgs.to_cdr(dds._wrap(wrapper, 0x1122334455667788, -2, req))
    assert data[:4] == b"\x00\x01\x00\x00"
    assert data[4:20] == struct.pack("<Qq", 0x1122334455667788, -2)
    assert data[20:] == msgs.to_cdr(req)[4:]
    assert wrapper.__idl_typename__ == "std_srvs::srv::dds_::SetBool_Request_"


@pytest.mark.dds
def test_publish_subscribe_with_every_preset(ros_domain_id):
    with Client(ros_domain_id) as a, Client(ros_domain_id) as b:
        for i, preset in enumerate(["sensor", "reliable", "latched", "default"]):
            topic = f"/harness_test/{preset}"
            sub = b.subscribe(topic, "head_msgs/msg/TrackedPoint", preset)
            pub = a.publisher(topic, "head_msgs/msg/TrackedPoint", preset)
            pub.wait_for_subscribers(1, timeout=10)
            sent = pub.publish({"x": 1.5 + i, "y": -2.25, "visible": True, "confidence": 0.5, "query_id": 7})
            got = sub.wait_for(lambda m: m.x == 1.5 + i, timeout=10)
            assert msgs.to_dict(got) == msgs.to_dict(sent)


@pytest.mark.dds
def test_latched_topic_reaches_a_late_subscriber(ros_domain_id):
    with Client(ros_domain_id) as a, Client(ros_domain_id) as b:
        pub = a.publisher("/estop", "std_msgs/msg/Bool", "latched")
        pub.publish({"data": True})
        sub = b.subscribe("/estop", "std_msgs/msg/Bool", "latched")
        assert sub.wait_for(timeout=10).data is True
        # A volatile subscriber joining late gets nothing.
        late = b.subscribe("/estop", "std_msgs/msg/Bool", "reliable")
        late.wait_for_publishers(1, timeout=10)
        time.sleep(0.5)
        assert late.messages == []


@pytest.mark.dds
def test_service_call_and_reply_matching(ros_domain_id):
    with Client(ros_domain_id) as server_side, Client(ros_domain_id) as c1, Client(ros_domain_id) as c2:
        server = server_side.service_server(
            "/harness_test/arm", "std_srvs/srv/SetBool",
            lambda req: {"success": req.data, "message": "armed" if req.data else "disarmed"})
        r1 = c1.service_call("/harness_test/arm", "std_srvs/srv/SetBool", {"data": True}, timeout=10)
        r2 = c2.service_call("/harness_test/arm", "std_srvs/SetBool", {"data": False}, timeout=10)
        # Each client gets its own reply, though both see every reply on rr/...Reply.
        assert (r1.success, r1.message) == (True, "armed")
        assert (r2.success, r2.message) == (False, "disarmed")
        assert [r.data for r in server.requests] == [True, False]


@pytest.mark.dds
def test_waits_are_bounded(ros_domain_id):
    with Client(ros_domain_id) as c:
        sub = c.subscribe("/nobody", "std_msgs/msg/String")
        t0 = time.monotonic()
        with pytest.raises(TimeoutError, match="/nobody"):
            sub.wait_for(timeout=0.3)
        with pytest.raises(TimeoutError, match="service /nobody"):
            c.service_call("/nobody", "std_srvs/srv/Trigger", timeout=0.3)
        assert time.monotonic() - t0 < 3


@pytest.mark.dds
def test_action_client_speaks_the_action_wire_types(ros_domain_id):
    """Against a stand-in server made of the harness's own pieces: names and types of the ROS 2 action
    protocol (send_goal / get_result services, feedback topic) line up."""
    with Client(ros_domain_id) as server_side, Client(ros_domain_id) as c:
        send = server_side.service_server("/deliver/_action/send_goal", "head_msgs/action/Deliver_SendGoal",
                                          lambda req: {"accepted": True, "stamp": {"sec": 12}})
        server_side.service_server(
            "/deliver/_action/get_result", "head_msgs/action/Deliver_GetResult",
            lambda req: {"status": 4, "result": {"success": True, "reason": "touched", "hand_error_m": 0.05}})
        feedback = server_side.publisher("/deliver/_action/feedback", "head_msgs/action/Deliver_FeedbackMessage")
        action = c.action_client("/deliver", "head_msgs/action/Deliver")
        accepted, goal_id = action.send_goal({"pixel": {"point": {"x": 320.0, "y": 240.0}}, "timeout_s": 60.0},
                                             timeout=10)
        assert accepted
        request = send.requests[0]
        assert bytes(request.goal_id.uuid) == goal_id
        assert (request.goal.pixel.point.x, request.goal.timeout_s) == (320.0, 60.0)
        feedback.wait_for_subscribers(1, timeout=10)
        feedback.publish({"goal_id": {"uuid": list(goal_id)}, "feedback": {"phase": 1, "distance_m": 2.5}})
        action.feedback.wait_for(lambda m: bytes(m.goal_id.uuid) == goal_id, timeout=10)
        assert [f.phase for f in action.feedback_of(goal_id)] == [1]
        result = action.get_result(goal_id, timeout=10)
        assert (result.status, result.result.success, result.result.reason) == (4, True, "touched")


@pytest.mark.dds
def test_a_subscription_keeps_the_latest_and_counts_all(ros_domain_id):
    with Client(ros_domain_id) as a, Client(ros_domain_id) as b:
        sub = b.subscribe("/counting", "std_msgs/msg/Int32", QosProfile("reliable", "volatile", 100), keep=3)
        pub = a.publisher("/counting", "std_msgs/msg/Int32", QosProfile("reliable", "volatile", 100))
        pub.wait_for_subscribers(1, timeout=10)
        for i in range(10):
            pub.publish({"data": i})
        sub.wait_for_count(10, timeout=10)
        assert sub.count == 10
        assert [m.data for m in sub.messages] == [7, 8, 9]
        mark = sub.count
        pub.publish({"data": 42})
        assert sub.wait_for(start=mark, timeout=10).data == 42
