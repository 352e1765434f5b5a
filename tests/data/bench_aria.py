"""Throughput of `aria-data aria` (same code as `headctl data aria`) on a synthetic 1408 px recording, with the
per-frame undistortion of projectaria-tools (`distort_by_calibration`) as the peer, measured in the same run.

Run: python tests/data/bench_aria.py [--frames-size 1408]
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from aria_helpers import aria_camera, aria_data_bin

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames-size", type=int, default=1408)
    a = ap.parse_args()
    binary = aria_data_bin(release=True)
    with tempfile.TemporaryDirectory() as tmp:
        rec, ds = Path(tmp) / "rec", Path(tmp) / "ds"
        subprocess.run([sys.executable, str(HERE / "synthetic_recording.py"), str(rec), "--frames-size",
                        str(a.frames_size)], check=True)
        started = time.perf_counter()
        out = subprocess.run([binary, "aria", str(rec), "--out", str(ds)], check=True, capture_output=True, text=True)
        wall = time.perf_counter() - started
        n_samples = sum(1 for _ in (ds / "samples.jsonl").open())
        print(out.stdout.strip())
        print(f"aria-data aria: {n_samples} samples in {wall:.2f} s wall = {n_samples / wall:.1f} frames/s "
              f"(includes reading the MPS files and PNG decode/encode)")

        from PIL import Image
        from projectaria_tools.core import calibration
        frames = sorted((rec / "frames").glob("*.png"))[:20]
        images = [np.asarray(Image.open(f)) for f in frames]
        cam = aria_camera()
        if a.frames_size != cam.get_image_size()[0]:
            cam = calibration.rescale_camera_calibration(cam, np.array([a.frames_size] * 2, dtype=np.int32),
                                                         calibration.DeviceVersion.Gen1)
        pinhole = calibration.get_linear_camera_calibration(640, 480, 320.0)
        started = time.perf_counter()
        for im in images:
            calibration.distort_by_calibration(im, pinhole, cam)
        peer = len(images) / (time.perf_counter() - started)
        print(f"projectaria-tools distort_by_calibration alone (no I/O, no homography): {peer:.1f} frames/s; "
              f"ratio aria-data end-to-end / peer undistortion = {n_samples / wall / peer:.2f}")


if __name__ == "__main__":
    main()
