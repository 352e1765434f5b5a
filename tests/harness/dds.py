"""A small ROS 2 client over Cyclone DDS (the ``cyclonedds`` wheel), no ROS install needed.

It speaks what ROS 2 puts on DDS: topic ``/x`` is the DDS topic ``rt/x`` with the type
``pkg::msg::dds_::Name_``; a service ``/s`` is the pair ``rq/sRequest`` / ``rr/sReply`` carrying
``pkg::srv::dds_::Name_Request_`` / ``Name_Response_`` preceded by rmw_cyclonedds' request header
``{uint64 guid; int64 seq}`` (the client's id and a sequence number the server echoes back).

    from harness.dds import Client
    with Client(domain_id=42) as c:
        sub = c.subscribe("/chatter", "std_msgs/msg/String")
        pub = c.publisher("/chatter", "std_msgs/msg/String")
        pub.wait_for_subscribers(1, timeout=5)
        pub.publish({"data": "hi"})
        msg = sub.wait_for(lambda m: m.data == "hi", timeout=5)

Every wait is bounded and raises :class:`TimeoutError` with what was waited for.
"""

from __future__ import annotations

import itertools
import math
import os
import random
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Union

from cyclonedds.core import DDSException, Listener, Policy, Qos
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlMeta, IdlStruct
from cyclonedds.idl import types as idl_types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from . import msgs
from .qos import QosProfile, resolve

#: Poll period of the bounded waits, seconds.
POLL_PERIOD_S = 0.01
#: Default upper bound of waits, seconds.
DEFAULT_TIMEOUT_S = 10.0
#: Extra wait after a service first matches, so the server has discovered this client too, seconds.
SERVICE_SETTLE_S = 0.5
# An action's get_result request is sent again this often until the result comes (the server answers
# every copy; see ServiceClient.call).
RESULT_RESEND_S = 2.0
#: Messages a subscription keeps by default (about 30 s of a 300 Hz stream).
DEFAULT_KEEP = 10000


def ros_topic_to_dds(name: str, prefix: str = "rt") -> str:
    """``/a/b`` or ``a/b`` (relative to the root namespace) → ``rt/a/b``."""
    if not name or name == "/":
        raise ValueError(f"invalid ROS topic name {name!r}")
    return f"{prefix}/{name.lstrip('/')}"


def _dds_qos(p: QosProfile) -> Qos:
    reliability = (
        Policy.Reliability.Reliable(duration(seconds=1))
        if p.reliability == "reliable"
        else Policy.Reliability.BestEffort
    )
    durability = (
        Policy.Durability.TransientLocal if p.durability == "transient_local" else Policy.Durability.Volatile
    )
    # ROS 2 writes XCDR1 (plain CDR); ask for it so XCDR2-capable peers and this wheel agree.
    return Qos(
        reliability,
        durability,
        Policy.History.KeepLast(p.depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def _localhost_only() -> bool:
    return os.environ.get("ROS_LOCALHOST_ONLY") == "1" or os.environ.get(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", ""
    ).upper() == "LOCALHOST"


#: Cyclone configuration for localhost-only discovery, as rmw_cyclonedds does for ROS_LOCALHOST_ONLY=1.
_LOCALHOST_CONFIG = (
    "<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
    "<NetworkInterface name=\"lo\" multicast=\"true\"/>"
    "</Interfaces></General></Domain></CycloneDDS>"
)


#: Domains created with the localhost configuration, one per id and process (Cyclone allows one).
_DOMAINS: Dict[int, Domain] = {}
_DOMAINS_LOCK = threading.Lock()


def _configured_domain(domain_id: int) -> Domain:
    # The Domain object carries the configuration; it must outlive every participant on it.
    with _DOMAINS_LOCK:
        if domain_id not in _DOMAINS:
            _DOMAINS[domain_id] = Domain(domain_id, _LOCALHOST_CONFIG)
        return _DOMAINS[domain_id]


@dataclass
class Received:
    """One received sample and when it arrived (``time.monotonic()``)."""

    message: Any
    received_at: float


class Subscription:
    """Collects every sample of one topic; thread-safe, filled by Cyclone's listener thread."""

    def __init__(self, client: "Client", topic: str, type_name: str, qos: QosProfile, dds_topic: str,
                 keep: int = DEFAULT_KEEP):
        self.topic = topic
        self.type_name = msgs.canonical_type_name(type_name)
        self.qos = qos
        self._cond = threading.Condition()
        self._received: List[Received] = []
        #: At most this many messages are kept (the oldest go first); :attr:`count` counts them all.
        self.keep = keep
        self.count = 0
        #: Set by Client.close before the reader is deleted; the listener then does nothing.
        self.closed = False
        cls = msgs.get(type_name)
        self._topic = client._topic(dds_topic, cls)
        listener = Listener(on_data_available=self._on_data)
        self.reader = DataReader(client.participant, self._topic, qos=_dds_qos(qos), listener=listener)
        # Samples that arrive while the reader is being created (transient local history) reach a
        # listener that cannot see the reader yet: take them now.
        self._on_data(self.reader)

    def _on_data(self, reader: Optional[DataReader]) -> None:
        reader = reader or getattr(self, "reader", None)
        if reader is None or self.closed:
            return
        with self._cond:
            while True:
                try:
                    samples = reader.take(N=256)
                except DDSException:
                    if self.closed:  # the listener fired while the client was being closed
                        return
                    raise
                if not samples:
                    break
                now = time.monotonic()
                for s in samples:
                    # Samples without valid data (disposals) are not messages.
                    info = getattr(s, "sample_info", None)
                    if info is not None and not info.valid_data:
                        continue
                    self._received.append(Received(s, now))
                    self.count += 1
            if len(self._received) > self.keep:
                del self._received[: len(self._received) - self.keep]
            self._cond.notify_all()

    @property
    def messages(self) -> List[Any]:
        """Every message received so far, oldest first (a copy)."""
        with self._cond:
            return [r.message for r in self._received]

    @property
    def received(self) -> List[Received]:
        with self._cond:
            return list(self._received)

    def clear(self) -> None:
        """Forgets the messages kept so far (:attr:`count` goes on counting)."""
        with self._cond:
            self._received.clear()

    def wait_for(
        self, predicate: Callable[[Any], bool] = lambda m: True, timeout: float = DEFAULT_TIMEOUT_S,
        start: Optional[int] = None,
    ) -> Any:
        """The first message for which ``predicate`` holds, among those kept and those to come.

        ``start`` (a value of :attr:`count`) skips the messages received before it. Raises
        TimeoutError after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            # Absolute message numbers: self._received[0] is number count - len(_received).
            checked = start if start is not None else self.count - len(self._received)
            while True:
                first_kept = self.count - len(self._received)
                checked = max(checked, first_kept)
                while checked < self.count:
                    m = self._received[checked - first_kept].message
                    checked += 1
                    if predicate(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(
                        f"no matching {self.type_name} on {self.topic} within {timeout} s "
                        f"({self.count} received)"
                    )
                self._cond.wait(min(left, 0.1))

    def wait_for_count(self, n: int, timeout: float = DEFAULT_TIMEOUT_S) -> List[Any]:
        """Waits until at least ``n`` messages have arrived in all; returns those kept."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(
                        f"{self.count}/{n} {self.type_name} on {self.topic} within {timeout} s"
                    )
                self._cond.wait(min(left, 0.1))
            return [r.message for r in self._received]

    def matched_count(self) -> int:
        return len(self.reader.get_matched_publications())

    def wait_for_publishers(self, n: int = 1, timeout: float = DEFAULT_TIMEOUT_S) -> None:
        _wait_until(lambda: self.matched_count() >= n, timeout, f"{n} publisher(s) on {self.topic}")


class Publisher:
    def __init__(self, client: "Client", topic: str, type_name: str, qos: QosProfile, dds_topic: str):
        self.topic = topic
        self.type_name = msgs.canonical_type_name(type_name)
        self.qos = qos
        self._cls = msgs.get(type_name)
        self._topic = client._topic(dds_topic, self._cls)
        self.writer = DataWriter(client.participant, self._topic, qos=_dds_qos(qos))

    def publish(self, message: Union[IdlStruct, Mapping[str, Any], None] = None) -> Any:
        """Publishes a message (an instance of the generated class or a dict); returns it."""
        if message is None or isinstance(message, Mapping):
            message = msgs.from_dict(self.type_name, message or {})
        elif not isinstance(message, self._cls):
            raise TypeError(f"{self.topic}: expected {self.type_name}, got {type(message).__name__}")
        self.writer.write(message)
        return message

    def matched_count(self) -> int:
        return len(self.writer.get_matched_subscriptions())

    def wait_for_subscribers(self, n: int = 1, timeout: float = DEFAULT_TIMEOUT_S) -> None:
        _wait_until(lambda: self.matched_count() >= n, timeout, f"{n} subscriber(s) on {self.topic}")


def _wait_until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(POLL_PERIOD_S)


def _wrap(cls: type, guid: int, seq: int, payload: IdlStruct) -> IdlStruct:
    """A service wire sample (see :func:`_wrapper_class`) from its header and request/response."""
    values = {f: getattr(payload, f) for f in cls.__payload_fields__}
    return cls(rmw_guid=guid, rmw_seq=seq, **values)


def _payload(sample: IdlStruct) -> IdlStruct:
    """The request/response inside a service wire sample."""
    cls = type(sample)
    return cls.__payload_class__(**{f: getattr(sample, f) for f in cls.__payload_fields__})


def _wrapper_class(inner: type, typename: str, class_name: str) -> type:
    """``struct { uint64 guid; int64 seq; <the members of inner> }`` under the service's DDS type name.

    In XCDR1 the 16-byte header keeps the request's alignment, so this is byte for byte what
    rmw_cyclonedds writes. (The members are inlined rather than nested because a nested class with
    the same DDS type name as its container confuses Cyclone's type registry.)
    """
    import dataclasses

    inner_fields = list(inner.__annotations__)
    clash = {"rmw_guid", "rmw_seq"} & set(inner_fields)
    if clash:
        raise ValueError(f"{typename}: member names {sorted(clash)} are reserved for the request header")
    ns = IdlMeta.__prepare__(class_name, (IdlStruct,), typename=typename)
    ns["__annotations__"].update({"rmw_guid": idl_types.uint64, "rmw_seq": idl_types.int64})
    ns["__annotations__"].update(inner.__annotations__)
    ns["__module__"] = __name__
    cls = dataclasses.dataclass(IdlMeta(class_name, (IdlStruct,), ns))
    cls.__payload_class__ = inner
    cls.__payload_fields__ = inner_fields
    return cls


class ServiceClient:
    """Calls one ROS 2 service with rmw_cyclonedds' request/reply mapping."""

    _counter = itertools.count(1)

    def __init__(self, client: "Client", name: str, srv_type: str, qos: QosProfile):
        self.name = name
        self.srv_type = srv_type
        req_name, resp_name = _service_part_names(srv_type)
        req_def, resp_def = msgs.definition(req_name), msgs.definition(resp_name)
        self._req_cls = _wrapper_class(msgs.get(req_name), req_def.dds_type_name, f"{req_def.name}_wire")
        self._resp_cls = _wrapper_class(msgs.get(resp_name), resp_def.dds_type_name, f"{resp_def.name}_wire")
        self.request_type, self.response_type = req_name, resp_name
        base = name.lstrip("/")
        self._guid = random.getrandbits(64)
        self._settled = False
        self.closed = False
        self._seq = itertools.count(1)
        self._lock = threading.Condition()
        self._replies: Dict[int, Any] = {}
        dq = _dds_qos(qos)
        self._req_topic = client._topic(f"rq/{base}Request", self._req_cls)
        self._resp_topic = client._topic(f"rr/{base}Reply", self._resp_cls)
        self.writer = DataWriter(client.participant, self._req_topic, qos=dq)
        self.reader = DataReader(
            client.participant, self._resp_topic, qos=dq, listener=Listener(on_data_available=self._on_reply)
        )

    def _on_reply(self, reader: Optional[DataReader]) -> None:
        reader = reader or getattr(self, "reader", None)
        if reader is None or self.closed:
            return
        with self._lock:
            try:
                samples = reader.take(N=64)
            except DDSException:
                if self.closed:
                    return
                raise
            for s in samples:
                # Replies to every client of this service arrive here; keep ours.
                if isinstance(s, self._resp_cls) and s.rmw_guid == self._guid:
                    self._replies[s.rmw_seq] = _payload(s)
            self._lock.notify_all()

    def wait_for_service(self, timeout: float = DEFAULT_TIMEOUT_S) -> None:
        """Waits until the server's request reader and reply writer are matched.

        Matching is seen from this side only: the server may not have discovered this client's
        endpoints yet, and a request (or reply) sent before that is lost on a volatile topic, the
        usual ROS 2 service race. So the first time the service appears, wait a little longer.
        """
        if self._settled and self.writer.get_matched_subscriptions() and self.reader.get_matched_publications():
            return
        _wait_until(
            lambda: self.writer.get_matched_subscriptions() and self.reader.get_matched_publications(),
            timeout,
            f"service {self.name}",
        )
        time.sleep(SERVICE_SETTLE_S)
        self._settled = True

    def call(self, request: Union[IdlStruct, Mapping[str, Any], None] = None, timeout: float = DEFAULT_TIMEOUT_S,
             resend_s: Optional[float] = None):
        """Sends the request and returns the response (an instance of the generated class).

        With ``resend_s``, for an idempotent request only (one the server may answer twice, such as an
        action's get_result): sent again every ``resend_s`` until a reply to any of the copies comes. A
        request written before the server's reader has matched this client's writer is lost (volatile
        topics; discovery is slower on a loaded machine than ``wait_for_service``'s settle time), and
        nothing else would ever send it again.
        """
        deadline = time.monotonic() + timeout
        self.wait_for_service(timeout)
        if request is None or isinstance(request, Mapping):
            request = msgs.from_dict(self.request_type, request or {})
        sent: List[int] = []
        next_send = time.monotonic()
        with self._lock:
            while True:
                now = time.monotonic()
                if now >= next_send:
                    seq = next(self._seq)
                    sent.append(seq)
                    self.writer.write(_wrap(self._req_cls, self._guid, seq, request))
                    next_send = now + resend_s if resend_s else math.inf
                answered = next((q for q in sent if q in self._replies), None)
                if answered is not None:
                    reply = self._replies.pop(answered)
                    for q in sent:
                        self._replies.pop(q, None)
                    return reply
                left = deadline - now
                if left <= 0:
                    raise TimeoutError(f"no reply from service {self.name} within {timeout} s")
                self._lock.wait(min(left, 0.1, max(next_send - now, 0.0)))


class ServiceServer:
    """Answers one ROS 2 service (rmw_cyclonedds mapping) with ``handler(request) -> response``.

    The handler gets an instance of the generated request class and returns a response instance or
    dict; it runs on Cyclone's listener thread, so it must be quick. A handler that raises gets no
    reply sent (the client times out) and the error is kept in :attr:`errors`.
    """

    def __init__(self, client: "Client", name: str, srv_type: str, handler: Callable[[Any], Any], qos: QosProfile):
        self.name = name
        self.request_type, self.response_type = _service_part_names(srv_type)
        req_def, resp_def = msgs.definition(self.request_type), msgs.definition(self.response_type)
        self._req_cls = _wrapper_class(msgs.get(self.request_type), req_def.dds_type_name, f"{req_def.name}_wire")
        self._resp_cls = _wrapper_class(msgs.get(self.response_type), resp_def.dds_type_name, f"{resp_def.name}_wire")
        self.handler = handler
        self.closed = False
        self.requests: List[Any] = []
        self.errors: List[BaseException] = []
        base = name.lstrip("/")
        dq = _dds_qos(qos)
        self.writer = DataWriter(client.participant, client._topic(f"rr/{base}Reply", self._resp_cls), qos=dq)
        self.reader = DataReader(client.participant, client._topic(f"rq/{base}Request", self._req_cls), qos=dq,
                                 listener=Listener(on_data_available=self._on_request))
        self._on_request(self.reader)

    def _on_request(self, reader: Optional[DataReader]) -> None:
        reader = reader or getattr(self, "reader", None)
        if reader is None or not hasattr(self, "writer") or self.closed:
            return
        try:
            samples = reader.take(N=64)
        except DDSException:
            if self.closed:
                return
            raise
        for s in samples:
            if not isinstance(s, self._req_cls):
                continue
            request = _payload(s)
            self.requests.append(request)
            try:
                resp = self.handler(request)
                if resp is None or isinstance(resp, Mapping):
                    resp = msgs.from_dict(self.response_type, resp or {})
                self.writer.write(_wrap(self._resp_cls, s.rmw_guid, s.rmw_seq, resp))
            except BaseException as e:  # kept for the test to inspect; the client sees no reply
                self.errors.append(e)


def _service_part_names(srv_type: str) -> tuple:
    """(request, response) type names of ``pkg/srv/Name``, ``pkg/Name`` or ``pkg/action/Name_SendGoal``."""
    srv = srv_type.strip()
    if srv.count("/") == 1:
        pkg, n = srv.split("/")
        srv = f"{pkg}/srv/{n}"
    return msgs.canonical_type_name(f"{srv}_Request"), msgs.canonical_type_name(f"{srv}_Response")


class ActionClient:
    """A ROS 2 action client over plain DDS: the ``_action/send_goal``, ``get_result`` and
    ``cancel_goal`` services and the ``_action/feedback`` and ``_action/status`` topics."""

    def __init__(self, client: "Client", name: str, action_type: str):
        parts = action_type.strip().split("/")
        pkg, act = parts[0], parts[-1]
        self.name = name.rstrip("/")
        self.type_prefix = f"{pkg}/action/{act}"
        base = f"{self.name}/_action"
        self._client = client
        self.send_goal_service = client.service_client(f"{base}/send_goal", f"{self.type_prefix}_SendGoal")
        self.get_result_service = client.service_client(f"{base}/get_result", f"{self.type_prefix}_GetResult")
        self.cancel_service = client.service_client(f"{base}/cancel_goal", "action_msgs/srv/CancelGoal")
        self.feedback = client.subscribe(f"{base}/feedback", f"{self.type_prefix}_FeedbackMessage", "default")
        self.status = client.subscribe(f"{base}/status", "action_msgs/msg/GoalStatusArray", "latched")

    def send_goal(self, goal: Union[IdlStruct, Mapping[str, Any], None] = None,
                  timeout: float = DEFAULT_TIMEOUT_S) -> tuple:
        """Sends a goal; returns (accepted, goal_id bytes)."""
        goal_id = random.getrandbits(128).to_bytes(16, "little")
        if goal is None or isinstance(goal, Mapping):
            goal = msgs.from_dict(f"{self.type_prefix}_Goal", goal or {})
        req = msgs.from_dict(f"{self.type_prefix}_SendGoal_Request", {"goal_id": {"uuid": list(goal_id)}})
        req.goal = goal
        resp = self.send_goal_service.call(req, timeout)
        return resp.accepted, goal_id

    def get_result(self, goal_id: bytes, timeout: float = DEFAULT_TIMEOUT_S):
        """Blocks until the goal ends (bounded by ``timeout``); returns the GetResult response (status, result)."""
        return self.get_result_service.call({"goal_id": {"uuid": list(goal_id)}}, timeout, resend_s=RESULT_RESEND_S)

    def cancel(self, goal_id: bytes, timeout: float = DEFAULT_TIMEOUT_S):
        return self.cancel_service.call({"goal_info": {"goal_id": {"uuid": list(goal_id)}}}, timeout)

    def feedback_of(self, goal_id: bytes) -> List[Any]:
        return [m.feedback for m in self.feedback.messages if bytes(m.goal_id.uuid) == goal_id]


class Client:
    """One DDS participant on ``domain_id`` (default: ``ROS_DOMAIN_ID`` or 0)."""

    def __init__(self, domain_id: Optional[int] = None, localhost_only: Optional[bool] = None):
        if domain_id is None:
            domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        if not 0 <= domain_id <= 232:
            raise ValueError(f"domain_id {domain_id} is outside ROS 2's range [0, 232]")
        self.domain_id = domain_id
        if localhost_only is None:
            localhost_only = _localhost_only()
        self._domain = _configured_domain(domain_id) if localhost_only else None
        self.participant = DomainParticipant(domain_id)
        self._topics: Dict[str, Topic] = {}
        self._services: Dict[str, ServiceClient] = {}
        self.subscriptions: List[Subscription] = []
        self.publishers: List[Publisher] = []
        self.servers: List[ServiceServer] = []

    def _topic(self, dds_name: str, cls: type) -> Topic:
        key = f"{dds_name}|{cls.__idl_typename__}|{id(cls)}"
        if key not in self._topics:
            self._topics[key] = Topic(self.participant, dds_name, cls)
        return self._topics[key]

    def publisher(self, topic: str, type_name: str, qos: Union[QosProfile, str, None] = None,
                  raw_dds_name: bool = False) -> Publisher:
        """A publisher on the ROS topic ``topic`` (or the DDS topic itself with ``raw_dds_name``)."""
        p = resolve(qos)
        dds = topic if raw_dds_name else ros_topic_to_dds(topic)
        pub = Publisher(self, topic, type_name, p, dds)
        self.publishers.append(pub)
        return pub

    def subscribe(self, topic: str, type_name: str, qos: Union[QosProfile, str, None] = None,
                  raw_dds_name: bool = False, keep: int = DEFAULT_KEEP) -> Subscription:
        """A subscription collecting the messages of ``topic`` (the last ``keep``); see :class:`Subscription`."""
        p = resolve(qos)
        dds = topic if raw_dds_name else ros_topic_to_dds(topic)
        sub = Subscription(self, topic, type_name, p, dds, keep=keep)
        self.subscriptions.append(sub)
        return sub

    def service_client(self, name: str, srv_type: str, qos: Union[QosProfile, str, None] = None) -> ServiceClient:
        key = f"{name}|{srv_type}"
        if key not in self._services:
            self._services[key] = ServiceClient(self, name, srv_type, resolve(qos))
        return self._services[key]

    def service_call(self, name: str, srv_type: str, request=None, timeout: float = DEFAULT_TIMEOUT_S):
        """Calls service ``name`` of type ``pkg/srv/Name`` (or ``pkg/Name``) and returns the response."""
        return self.service_client(name, srv_type).call(request, timeout)

    def service_server(self, name: str, srv_type: str, handler: Callable[[Any], Any],
                       qos: Union[QosProfile, str, None] = None) -> ServiceServer:
        """Serves ``name``; see :class:`ServiceServer`."""
        server = ServiceServer(self, name, srv_type, handler, resolve(qos))
        self.servers.append(server)
        return server

    def action_client(self, name: str, action_type: str) -> ActionClient:
        """A client of the action ``name`` of type ``pkg/action/Name``; see :class:`ActionClient`."""
        return ActionClient(self, name, action_type)

    def discovery_info(self) -> Subscription:
        """A subscription to ``ros_discovery_info`` (the nodes of every ROS 2 participant)."""
        return self.subscribe(
            "ros_discovery_info", "rmw_dds_common/msg/ParticipantEntitiesInfo",
            QosProfile("reliable", "transient_local", 1), raw_dds_name=True,
        )

    def close(self) -> None:
        """Deletes every DDS entity of this client (cyclonedds keeps them alive until deleted)."""
        if self.participant is None:
            return
        for owner in self.subscriptions + list(self._services.values()) + self.servers:
            owner.closed = True
        endpoints = []
        for sub in self.subscriptions:
            endpoints.append(sub.reader)
        for pub in self.publishers:
            endpoints.append(pub.writer)
        for svc in list(self._services.values()) + self.servers:
            endpoints += [svc.reader, svc.writer]
        for e in endpoints + list(self._topics.values()) + [self.participant]:
            # Entity.__del__ is cyclonedds' explicit delete (it also drops its registry entry).
            e.__del__()
        self.participant = None
        self.subscriptions.clear()
        self.publishers.clear()
        self._services.clear()
        self.servers.clear()
        self._topics.clear()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def node_names(infos: List[Any]) -> List[tuple]:
    """``(namespace, name)`` of every node in a list of ParticipantEntitiesInfo (latest per participant)."""
    latest: Dict[bytes, Any] = {}
    for info in infos:
        latest[bytes(info.gid.data)] = info
    return sorted((n.node_namespace, n.node_name) for i in latest.values() for n in i.node_entities_info_seq)
