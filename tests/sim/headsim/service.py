"""ROS 2 services over plain Cyclone DDS with rmw_cyclonedds' mapping: service /s is the topic pair
rq/sRequest / rr/sReply, each sample the 16-byte request header {uint64 guid; int64 seq} followed by the
request/response fields, under the type name `pkg::srv::dds_::Name_Request_` / `Name_Response_`.

The wire classes are flat (header fields, then the message's own fields): a wrapper struct that nested the
message under the *same* type name would be a self-referencing type, which Cyclone's XTypes rejects.
"""
from __future__ import annotations

import dataclasses
import itertools
import random
import time

from cyclonedds.idl import IdlMeta, IdlStruct
from cyclonedds.idl import types as idl_types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from harness import msgs
from harness import qos as Q
from harness.dds import _dds_qos

_cache: dict[str, type] = {}


def wire_class(type_name: str) -> type:
    """Flat wire class of a service request or response (e.g. std_srvs/srv/Trigger_Request)."""
    name = msgs.canonical_type_name(type_name)
    if name not in _cache:
        inner = msgs.get(name)
        d = msgs.definition(name)
        cls_name = d.name + "_wire"
        ns = IdlMeta.__prepare__(cls_name, (IdlStruct,), typename=d.dds_type_name)
        ns["__annotations__"].update({"request_guid": idl_types.uint64, "request_seq": idl_types.int64})
        ns["__annotations__"].update(inner.__annotations__)
        for f in dataclasses.fields(inner):
            if f.default is not dataclasses.MISSING:
                ns[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:
                ns[f.name] = dataclasses.field(default_factory=f.default_factory)
        ns["__module__"] = __name__
        _cache[name] = dataclasses.dataclass(IdlMeta(cls_name, (IdlStruct,), ns))
    return _cache[name]


def _split(name: str, srv_type: str):
    base = name.lstrip("/")
    return (f"rq/{base}Request", wire_class(f"{srv_type}_Request"),
            f"rr/{base}Reply", wire_class(f"{srv_type}_Response"))


class ServiceServer:
    """Polled server: `poll(handler)` answers every pending request with handler(request) → dict of fields."""

    def __init__(self, client, name: str, srv_type: str):
        req_topic, self.req_cls, resp_topic, self.resp_cls = _split(name, srv_type)
        dq = _dds_qos(Q.DEFAULT)
        self.reader = DataReader(client.participant, client._topic(req_topic, self.req_cls), qos=dq)
        self.writer = DataWriter(client.participant, client._topic(resp_topic, self.resp_cls), qos=dq)

    def poll(self, handler) -> int:
        n = 0
        for req in self.reader.take(N=8):
            if getattr(req, "sample_info", None) is not None and not req.sample_info.valid_data:
                continue
            fields = handler(req)
            self.writer.write(self.resp_cls(request_guid=req.request_guid, request_seq=req.request_seq, **fields))
            n += 1
        return n


class ServiceCaller:
    """Blocking client with a bounded wait (for tests and tools)."""

    def __init__(self, client, name: str, srv_type: str):
        req_topic, self.req_cls, resp_topic, self.resp_cls = _split(name, srv_type)
        dq = _dds_qos(Q.DEFAULT)
        self.writer = DataWriter(client.participant, client._topic(req_topic, self.req_cls), qos=dq)
        self.reader = DataReader(client.participant, client._topic(resp_topic, self.resp_cls), qos=dq)
        self.guid = random.getrandbits(63)
        self._seq = itertools.count(1)
        self.name = name

    def call(self, timeout_s: float = 10.0, **fields):
        deadline = time.monotonic() + timeout_s
        while not (self.writer.get_matched_subscriptions() and self.reader.get_matched_publications()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"service {self.name} not available within {timeout_s} s")
            time.sleep(0.01)
        seq = next(self._seq)
        self.writer.write(self.req_cls(request_guid=self.guid, request_seq=seq, **fields))
        while time.monotonic() < deadline:
            for r in self.reader.take(N=8):
                if getattr(r, "request_guid", None) == self.guid and r.request_seq == seq:
                    return r
            time.sleep(0.005)
        raise TimeoutError(f"no reply from {self.name} within {timeout_s} s")
