"""Benchmark of `bag record`: recorder CPU use and dropped messages at the recording load of HEAD.

Publishes 640×480 rgb8 images at 30 Hz, unitree_hg LowState at 500 Hz and HandEyeTargets at 30 Hz
(nodes/bag/examples/bag_load_publisher.rs) for --duration-s seconds (60 by default) while `bag record -a`
records them, then prints the recorder's CPU use (% of one core, user + system from /proc over the
publishing window), sent / recorded / dropped per topic, the bag size and data rate, and as a peer
measured in the same run the CPU time rosbags' Writer needs just to write the same messages to a bag.
Goal: zero drops, under 25 % of one core.

Run inside a private network namespace (it sends DDS traffic):
    cd tests && ../.venv/bin/python -m harness.netns -- ../.venv/bin/python bag/bench_record.py [--duration-s 60]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from harness import netns, procs  # noqa: E402

CPU_GOAL_PERCENT = 25.0
CLK_TCK = os.sysconf("SC_CLK_TCK")


def find(name: str, sub: str = "") -> Path:
    for d in procs.bin_dirs():
        p = d / sub / name if sub else d / name
        if p.is_file():
            return p
    sys.exit(f"{name} is not built: cargo build --release -p bag --bins --examples")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--compression", choices=["none", "zstd"], default="none")
    ap.add_argument("--keep", action="store_true", help="keep the bag folder")
    args = ap.parse_args()
    if not netns.inside() and os.environ.get("HEAD_ALLOW_HOST_NETWORK") != "1":
        sys.exit("run inside a private network namespace: python -m harness.netns -- python bag/bench_record.py")

    bag_cmd = [str(find("head-bag"))]
    publisher = find("bag_load_publisher", "examples")
    work = Path(tempfile.mkdtemp(prefix="bag-bench-"))
    bag, report = work / "bench", work / "sent.json"
    env = procs.ros_env(procs.next_domain_id())
    rec = subprocess.Popen(bag_cmd + ["record", "-a", "-o", str(bag), "--compression", args.compression],
                           env=env, stderr=subprocess.PIPE, text=True)
    pub = subprocess.Popen([str(publisher), "--duration-s", str(args.duration_s), "--report", str(report)],
                           env=env, stderr=subprocess.PIPE, text=True)
    # The publishing window starts when the publisher says so.
    line = pub.stderr.readline()
    while line and "publishing for" not in line:
        line = pub.stderr.readline()
    cpu0, t0 = cpu_seconds(rec.pid), time.monotonic()
    pub_rest = pub.stderr.read()
    pub.wait()
    cpu1, t1 = cpu_seconds(rec.pid), time.monotonic()
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    _, rec_err = rec.communicate(timeout=60)
    if pub.returncode != 0 or rec.returncode != 0:
        print(pub_rest, rec_err, file=sys.stderr)
        return 1
    cpu_percent = 100.0 * (cpu1 - cpu0) / (t1 - t0)

    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    sent = json.loads(report.read_text())
    typestore = get_typestore(Stores.ROS2_JAZZY)
    recorded: dict = {}
    messages = []
    with AnyReader([bag], default_typestore=typestore) as reader:
        conns = {c.topic: c for c in reader.connections}
        for c, t, raw in reader.messages():
            recorded.setdefault(c.topic, []).append(bytes(raw))
            messages.append((c.topic, t, bytes(raw)))

    # Peer: rosbags writing the same messages (serialized bytes as they are) to an MCAP bag.
    peer_dir = work / "rosbags_copy"
    c0 = time.process_time()
    with Writer(peer_dir, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        out = {t: w.add_connection(t, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest or "RIHS01_" + "0" * 64)
               for t, c in conns.items()}
        for topic, t, raw in messages:
            w.write(out[topic], t, raw)
    peer_cpu_s = time.process_time() - c0

    total_bytes = sum(len(m[2]) for m in messages)
    print(f"bag record benchmark: {args.duration_s:.0f} s, compression {args.compression}")
    print(f"{'topic':<24}{'type':<34}{'sent':>8}{'recorded':>10}{'dropped':>9}{'payload ok':>12}")
    drops_total = 0
    for topic, s in sorted(sent.items()):
        got = recorded.get(topic, [])
        ok = sum(1 for raw, crc, n in zip(got, s["crc32"], s["len"])
                 if len(raw) - n <= 3 and not any(raw[n:]) and zlib.crc32(raw[:n]) == crc)
        dropped = s["sent"] - len(got)
        drops_total += max(dropped, 0)
        print(f"{topic:<24}{s['type']:<34}{s['sent']:>8}{len(got):>10}{dropped:>9}{ok:>12}")
        if dropped > 0:
            crcs = [zlib.crc32(raw[:n]) for raw, n in zip(got, s["len"])]
            have = set(crcs)
            missing = [i for i, c in enumerate(s["crc32"]) if c not in have]
            print(f"    missing message indices (of {s['sent']}): {missing[:20]}")
    gaps = [ln.strip() for ln in rec_err.splitlines() if "dropped" in ln]
    print(f"recorder's own count: {gaps[-1] if gaps else '(none printed)'}")
    size = sum(p.stat().st_size for p in bag.glob("*.mcap"))
    print(f"bag: {size / 2**20:.1f} MiB, {total_bytes / 2**20 / (t1 - t0):.1f} MiB/s of payload")
    print(f"recorder CPU: {cpu_percent:.1f} % of one core (goal < {CPU_GOAL_PERCENT:.0f} %), "
          f"{cpu1 - cpu0:.2f} s over {t1 - t0:.1f} s")
    rec_cpu_s = cpu1 - cpu0
    print(f"peer (rosbags Writer, writing only, same messages): {peer_cpu_s:.2f} s CPU; "
          f"recorder (DDS receive + write) / rosbags write = {rec_cpu_s / peer_cpu_s:.2f}")
    print(f"dropped messages: {drops_total} (goal 0)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"kept {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
