"""The interface of :class:`harness.dds.Client` on rclpy, for machines with a ROS 2 install.

UNTESTED here: this machine has no ROS 2 (rclpy is not importable), so this module has never run.
It needs the project's interface packages built and sourced (``colcon build`` of ``msgs/head_msgs``
and ``msgs/unitree_hg``) so that ``head_msgs.msg`` etc. import. Messages are rclpy's own classes;
dicts are turned into them with ``rosidl_runtime_py.set_message_fields``.
"""

from __future__ import annotations

import importlib
import threading
import time
from typing import Any, Callable, List, Mapping, Optional

import rclpy  # noqa: F401  (this module is only imported when rclpy is available)
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import msgs as project_msgs
from .dds import DEFAULT_TIMEOUT_S, Received, _wait_until
from .qos import QosProfile, resolve


def _ros_class(type_name: str):
    name = project_msgs.canonical_type_name(type_name)
    pkg, kind, n = name.split("/")
    if kind == "srv":
        base = n.rsplit("_", 1)[0]
        return getattr(importlib.import_module(f"{pkg}.srv"), base)
    return getattr(importlib.import_module(f"{pkg}.{kind}"), n)


def _qos(p: QosProfile) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=p.depth,
        reliability=ReliabilityPolicy.RELIABLE if p.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if p.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


def _fill(cls, data):
    from rosidl_runtime_py.set_message import set_message_fields

    m = cls()
    set_message_fields(m, dict(data or {}))
    return m


class Subscription:
    def __init__(self, client: "Client", topic: str, type_name: str, qos: QosProfile):
        self.topic, self.type_name = topic, type_name
        self._cond = threading.Condition()
        self._received: List[Received] = []
        self.sub = client.node.create_subscription(_ros_class(type_name), topic, self._on_msg, _qos(qos))
        self._node = client.node

    def _on_msg(self, m):
        with self._cond:
            self._received.append(Received(m, time.monotonic()))
            self._cond.notify_all()

    @property
    def messages(self) -> List[Any]:
        with self._cond:
            return [r.message for r in self._received]

    def wait_for(self, predicate: Callable[[Any], bool] = lambda m: True, timeout: float = DEFAULT_TIMEOUT_S,
                 start: int = 0):
        deadline = time.monotonic() + timeout
        checked = start
        with self._cond:
            while True:
                while checked < len(self._received):
                    m = self._received[checked].message
                    checked += 1
                    if predicate(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no matching {self.type_name} on {self.topic} within {timeout} s")
                self._cond.wait(min(left, 0.1))

    def matched_count(self) -> int:
        return self._node.count_publishers(self.topic)

    def wait_for_publishers(self, n: int = 1, timeout: float = DEFAULT_TIMEOUT_S) -> None:
        _wait_until(lambda: self.matched_count() >= n, timeout, f"{n} publisher(s) on {self.topic}")


class Publisher:
    def __init__(self, client: "Client", topic: str, type_name: str, qos: QosProfile):
        self.topic, self.type_name = topic, type_name
        self._cls = _ros_class(type_name)
        self.pub = client.node.create_publisher(self._cls, topic, _qos(qos))

    def publish(self, message=None):
        if message is None or isinstance(message, Mapping):
            message = _fill(self._cls, message)
        self.pub.publish(message)
        return message

    def matched_count(self) -> int:
        return self.pub.get_subscription_count()

    def wait_for_subscribers(self, n: int = 1, timeout: float = DEFAULT_TIMEOUT_S) -> None:
        _wait_until(lambda: self.matched_count() >= n, timeout, f"{n} subscriber(s) on {self.topic}")


class Client:
    def __init__(self, domain_id: Optional[int] = None):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("head_harness", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def publisher(self, topic: str, type_name: str, qos=None) -> Publisher:
        return Publisher(self, topic, type_name, resolve(qos))

    def subscribe(self, topic: str, type_name: str, qos=None) -> Subscription:
        return Subscription(self, topic, type_name, resolve(qos))

    def service_call(self, name: str, srv_type: str, request=None, timeout: float = DEFAULT_TIMEOUT_S):
        parts = srv_type.strip().split("/")
        pkg, srv_name = parts[0], parts[-1]
        srv = getattr(importlib.import_module(f"{pkg}.srv"), srv_name)
        cli = self.node.create_client(srv, name)
        if not cli.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {name} not available within {timeout} s")
        if request is None or isinstance(request, Mapping):
            request = _fill(srv.Request, request)
        future = cli.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no reply from service {name} within {timeout} s")
            time.sleep(0.01)
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
