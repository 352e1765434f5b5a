"""Throughput of `aria-data robot` (`headctl data robot`) on a synthetic bag of full-size navigation images.

Writes a bag like the simulator records (640 x 480 rgb8 at 30 Hz, head pose at 100 Hz, targets at 30 Hz) with
rosbags, converts it and prints images per second of the whole conversion (both passes over the bag, PNG
writing included), plus rosbags' own read rate of the same bag as a peer (deserialising every image message).

Run: python tests/data/bench_robot.py [--duration-s 15] [--frame-stride 1]   (needs about 0.6 GB in $TMPDIR)
"""
import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import synthetic_bag  # noqa: E402
from aria_helpers import aria_data_bin  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration-s", type=float, default=15.0)
    ap.add_argument("--frame-stride", type=int, default=1)
    a = ap.parse_args()
    # a full-size camera at the simulator's rate; the geometry stays that of the synthetic bag
    synthetic_bag.WIDTH, synthetic_bag.HEIGHT, synthetic_bag.FOCAL_PX = 640, 480, 320.0
    synthetic_bag.K = synthetic_bag.np.array([[320.0, 0, 319.5], [0, 320.0, 239.5], [0, 0, 1]])
    synthetic_bag.IMAGE_RATE_HZ = 30
    synthetic_bag.DURATION_S = a.duration_s
    synthetic_bag.WALK_S = max(1.0, a.duration_s - synthetic_bag.STAND_S - 2.0)
    synthetic_bag.TURN_RAD = 0.0   # the cup stays in view: every frame with a full horizon becomes a sample
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bag = synthetic_bag.write_bag(tmp, with_tracks=True)
        size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
        (tmp / "clips.yaml").write_text(f"clips:\n  - {{name: all, start_s: 0.0, end_s: {a.duration_s}}}\n")
        started = time.perf_counter()
        done = subprocess.run([aria_data_bin(release=True), "robot", str(bag), "-o", str(tmp / "ds"),
                               "--urdf", str(tmp / "robot.urdf"), "--frame-stride", str(a.frame_stride),
                               "--clips", str(tmp / "clips.yaml")],
                              capture_output=True, text=True, check=True)
        wall_s = time.perf_counter() - started
        print(done.stdout.strip())
        samples = int(re.search(r"-> (\d+) samples", done.stdout).group(1))
        images = int(re.search(r"^(\d+) images", done.stdout).group(1))

        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        started = time.perf_counter()
        n = 0
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            conns = [c for c in reader.connections if c.topic == "/nav_camera/image_raw"]
            for c, _, raw in reader.messages(connections=conns):
                reader.deserialize(raw, c.msgtype)
                n += 1
        rosbags_s = time.perf_counter() - started
    print(f"bag {size_mb:.0f} MB, {images} images 640x480: aria-data robot {wall_s:.2f} s wall, "
          f"{images / wall_s:.1f} bag images/s, {samples / wall_s:.1f} samples (PNG written)/s; "
          f"peer rosbags read+deserialise only: {n / rosbags_s:.1f} images/s (ratio {images / wall_s / (n / rosbags_s):.2f})")


if __name__ == "__main__":
    main()
