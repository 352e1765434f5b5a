"""A polled ROS 2 service server over plain Cyclone DDS (rmw_cyclonedds mapping: rq/<name>Request and
rr/<name>Reply, each sample the 16-byte request header then the request/response fields).

The wire classes are the harness's own (harness.dds), so clients made with `harness.dds.Client.service_call` match
byte for byte. The harness's ServiceServer answers on Cyclone's listener thread; the simulator must handle a reset in
its own loop (it rebuilds the model), hence this polled variant.
"""
from __future__ import annotations

from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from harness import msgs
from harness import qos as Q
from harness.dds import _dds_qos, _service_part_names, _wrap, _wrapper_class


class ServiceServer:
    """`poll(handler)` answers every pending request with handler(request) → dict of response fields."""

    def __init__(self, client, name: str, srv_type: str):
        self.request_type, self.response_type = _service_part_names(srv_type)
        req_def, resp_def = msgs.definition(self.request_type), msgs.definition(self.response_type)
        self.req_cls = _wrapper_class(msgs.get(self.request_type), req_def.dds_type_name, f"{req_def.name}_wire")
        self.resp_cls = _wrapper_class(msgs.get(self.response_type), resp_def.dds_type_name, f"{resp_def.name}_wire")
        base = name.lstrip("/")
        dq = _dds_qos(Q.DEFAULT)
        self.reader = DataReader(client.participant, client._topic(f"rq/{base}Request", self.req_cls), qos=dq)
        self.writer = DataWriter(client.participant, client._topic(f"rr/{base}Reply", self.resp_cls), qos=dq)

    def poll(self, handler) -> int:
        n = 0
        for req in self.reader.take(N=8):
            if not isinstance(req, self.req_cls):  # disposals and other invalid samples
                continue
            response = msgs.from_dict(self.response_type, handler(req))
            self.writer.write(_wrap(self.resp_cls, req.rmw_guid, req.rmw_seq, response))
            n += 1
        return n
