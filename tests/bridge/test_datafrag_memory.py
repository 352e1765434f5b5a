"""Crafted RTPS DATA_FRAG submessages must not make a node allocate what their sampleSize announces
(issue #19). The bridge's DDS stack is rustdds, patched in third_party/rustdds (PATCH.md there).

A DATA_FRAG names the size of the whole sample it is a fragment of (sampleSize). Any host that can
reach a node's UDP ports can send one, with a made-up writer, to the node's discovery readers, which
accept writers they have not matched (that is how discovery works). rustdds 0.15.1 allocated and
zeroed a buffer of sampleSize bytes on the first fragment of every new sample: three 60-byte packets
took g1_bridge from 16 MB to 2.4 GB, and an OOM-killed bridge sends no damping to the robot.

Each test starts the bridge against no robot, sends packets written here from the RTPS
specification (not with project code) to the bridge's unicast ports, reads its resident memory
from /proc and checks that it is still running and still streaming rt/lowcmd.
"""
from __future__ import annotations

import os
import socket
import struct
import time

import pytest

from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

MB = 1_000_000
#: Allowed growth of the bridge's resident memory in the first two tests.
RSS_GROWTH_LIMIT = 10 * MB
#: third_party/rustdds: MAX_FRAGMENT_BYTES_PER_READER, what one reader may hold in incomplete samples.
READER_FRAGMENT_BYTES = 16 * 1024 * 1024

# Builtin entity ids (RTPS 2.3, 9.3.1.3): key (3 bytes) and kind.
SPDP_WRITER, SPDP_READER = bytes.fromhex("000100c2"), bytes.fromhex("000100c7")
SEDP_PUB_WRITER, SEDP_PUB_READER = bytes.fromhex("000003c2"), bytes.fromhex("000003c7")
SEDP_SUB_WRITER, SEDP_SUB_READER = bytes.fromhex("000004c2"), bytes.fromhex("000004c7")
DISCOVERY_READERS = [(SPDP_WRITER, SPDP_READER), (SEDP_PUB_WRITER, SEDP_PUB_READER),
                     (SEDP_SUB_WRITER, SEDP_SUB_READER)]


def rtps_datafrag(guid_prefix: bytes, writer_id: bytes, reader_id: bytes, sn: int, sample_size: int,
                  fragment_size: int, payload: bytes) -> bytes:
    """An RTPS 2.3 message: header, then one DATA_FRAG (id 0x16, little endian) carrying fragment 1."""
    assert len(guid_prefix) == 12
    header = b"RTPS" + bytes([2, 3]) + bytes([0xFF, 0x7E]) + guid_prefix  # version 2.3, unknown vendor
    body = struct.pack("<HH", 0, 28)  # extraFlags, octetsToInlineQos (no inline QoS follows)
    body += reader_id + writer_id
    body += struct.pack("<iI", sn >> 32, sn & 0xFFFFFFFF)  # writerSN
    body += struct.pack("<IHHI", 1, 1, fragment_size, sample_size)  # fragmentStartingNum=1, one fragment
    body += payload
    return header + struct.pack("<BBH", 0x16, 0x01, len(body)) + body


def rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for {pid}")


def udp_ports(pid: int) -> list[int]:
    """The local ports of the UDP sockets the process holds (/proc/PID/fd and /proc/net/udp)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    with open(f"/proc/{pid}/net/udp") as f:
        next(f)
        for line in f:
            cols = line.split()
            if cols[9] in inodes:
                ports.add(int(cols[1].split(":")[1], 16))
    return sorted(ports)


def unicast_ports(pid: int, domain_id: int) -> list[int]:
    """The node's discovery and user unicast ports: those of its UDP ports in the domain's block
    (RTPS 9.6.1.1: 7400 + 250 d + ...; the others are its sending sockets), but not the domain's
    multicast ports 7400 + 250 d and 7401 + 250 d, which every participant of the domain shares (a
    datagram sent to one may reach another participant)."""
    block = 7400 + 250 * domain_id
    ports = [p for p in udp_ports(pid) if block + 2 <= p < block + 250]
    assert ports, f"no unicast RTPS port among the UDP ports {udp_ports(pid)} of pid {pid}"
    return ports


def settled_rss(pid: int, timeout: float = 20.0) -> int:
    """The resident memory once it stops moving (two readings 1 s apart within 0.5 MB)."""
    deadline = time.monotonic() + timeout
    last = rss_bytes(pid)
    while time.monotonic() < deadline:
        time.sleep(1.0)
        now = rss_bytes(pid)
        if abs(now - last) < 0.5 * MB:
            return now
        last = now
    return last


def peak_rss(pid: int, seconds: float) -> int:
    """The largest resident memory seen while polling for ``seconds``."""
    peak = rss_bytes(pid)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.05)
        peak = max(peak, rss_bytes(pid))
    return peak


@pytest.fixture
def bridge(dds, procs, ros_domain_id):
    """The bridge, running PASSIVE against no robot, with rt/lowcmd seen by the test; (process, lowcmd)."""
    exe = require_executable("g1_bridge")
    lowcmd = dds.subscribe("/lowcmd", "unitree_hg/msg/LowCmd", "reliable", keep=100)
    proc = procs.node(exe.name)
    proc.wait_for_output("PASSIVE", timeout=30)
    lowcmd.wait_for_count(20, timeout=30)  # discovery done, streaming
    return proc, lowcmd


def assert_still_streaming(proc, lowcmd):
    assert proc.running(), f"g1_bridge exited with {proc.returncode}:\n{proc.output[-3000:]}"
    start = lowcmd.count
    lowcmd.wait_for_count(start + 20, timeout=15)
    assert proc.running()


def test_a_huge_sample_size_is_not_allocated(bridge, ros_domain_id):
    """Ten 60-byte DATA_FRAGs announcing a 2 GiB sample, to the discovery readers."""
    proc, lowcmd = bridge
    ports = unicast_ports(proc.pid, ros_domain_id)
    base = settled_rss(proc.pid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    growth = 0
    for i in range(10):
        writer, reader = DISCOVERY_READERS[i % len(DISCOVERY_READERS)]
        packet = rtps_datafrag(os.urandom(12), writer, reader, sn=1 + i, sample_size=0x7FFFFFFF,
                               fragment_size=4, payload=b"\0\0\0\0")
        assert len(packet) == 60
        for port in ports:
            sock.sendto(packet, ("127.0.0.1", port))
        # Stop at once if the node allocates: the unpatched one takes 2 GiB per packet.
        growth = peak_rss(proc.pid, 0.3) - base
        if growth >= RSS_GROWTH_LIMIT:
            break
    sock.close()
    growth = max(growth, peak_rss(proc.pid, 3.0) - base)
    print(f"\nports {ports}: RSS {base / MB:.1f} MB, grew by {growth / MB:.1f} MB after packet {i + 1}")
    assert growth < RSS_GROWTH_LIMIT, f"RSS grew by {growth / MB:.1f} MB after {i + 1} packet(s)"
    assert_still_streaming(proc, lowcmd)


def test_memory_follows_the_fragments_received_not_the_sample_size(bridge, ros_domain_id):
    """Twenty DATA_FRAGs of 1 KiB announcing a 4 MB sample each (under the limit on sample size), each
    from another made-up participant: what is held is what was sent, not 4 MB per packet."""
    proc, lowcmd = bridge
    ports = unicast_ports(proc.pid, ros_domain_id)
    base = settled_rss(proc.pid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i in range(20):
        writer, reader = DISCOVERY_READERS[i % len(DISCOVERY_READERS)]
        packet = rtps_datafrag(os.urandom(12), writer, reader, sn=1, sample_size=4_000_000,
                               fragment_size=1024, payload=os.urandom(1024))
        for port in ports:
            sock.sendto(packet, ("127.0.0.1", port))
        time.sleep(0.01)
    sock.close()
    growth = peak_rss(proc.pid, 3.0) - base
    print(f"\nports {ports}: RSS {base / MB:.1f} MB, grew by {growth / MB:.1f} MB")
    assert growth < RSS_GROWTH_LIMIT, f"RSS grew by {growth / MB:.1f} MB"
    assert_still_streaming(proc, lowcmd)


def test_incomplete_samples_are_bounded_per_reader(bridge, ros_domain_id):
    """1000 DATA_FRAGs of 60 kB (60 MB in all), each the first half of a 120 kB sample from another
    made-up participant, to the participant reader: it keeps at most READER_FRAGMENT_BYTES of them
    (the unpatched one kept 120 MB, allocated on arrival and held until its 10 s timeout)."""
    proc, lowcmd = bridge
    ports = unicast_ports(proc.pid, ros_domain_id)
    base = settled_rss(proc.pid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    half = os.urandom(60_000)
    for i in range(1000):
        packet = rtps_datafrag(os.urandom(12), SPDP_WRITER, SPDP_READER, sn=1, sample_size=120_000,
                               fragment_size=60_000, payload=half)
        sock.sendto(packet, ("127.0.0.1", ports[i % len(ports)]))
        if i % 10 == 9:
            time.sleep(0.005)  # within what the socket buffers hold
    sock.close()
    growth = peak_rss(proc.pid, 3.0) - base
    limit = READER_FRAGMENT_BYTES + RSS_GROWTH_LIMIT
    print(f"\nports {ports}: RSS {base / MB:.1f} MB, grew by {growth / MB:.1f} MB (limit {limit / MB:.1f} MB)")
    assert growth < limit, f"RSS grew by {growth / MB:.1f} MB"
    assert_still_streaming(proc, lowcmd)
