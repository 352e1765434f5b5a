"""Decodes an Aria `.vrs` recording into the folder layout `aria-data aria` reads, with projectaria-tools:

  OUT/frames/frames.csv + OUT/frames/NNNNNN.jpg   RGB frames (raw sensor orientation) and capture times (ns)
  OUT/calibration.json                            device calibration + "T_Device_CPF" (central pupil frame)

Copy or link the MPS outputs to OUT/mps/ (its slam/ and eye_gaze/ folders) and write OUT/clips.yaml.
Run: python decode_vrs.py RECORDING.vrs OUT [--every N]
"""
import argparse
import json
from pathlib import Path

import numpy as np


def se3_json(t):
    """Aria's pose JSON: Translation and UnitQuaternion [w, [x, y, z]]."""
    m = t.to_matrix()
    q = t.rotation().to_quat()[0]  # w, x, y, z
    return {"Translation": list(map(float, m[:3, 3])), "UnitQuaternion": [float(q[0]), list(map(float, q[1:]))]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("vrs", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--every", type=int, default=1, help="keep every n-th frame")
    ap.add_argument("--label", default="camera-rgb")
    a = ap.parse_args()
    from PIL import Image
    from projectaria_tools.core import calibration, data_provider

    provider = data_provider.create_vrs_data_provider(str(a.vrs))
    if provider is None:
        raise SystemExit(f"{a.vrs}: cannot open as a VRS recording")
    stream = provider.get_stream_id_from_label(a.label)
    device = provider.get_device_calibration()
    doc = json.loads(calibration.device_calibration_to_json_string(device))
    doc["T_Device_CPF"] = se3_json(device.get_transform_device_cpf())
    a.out.joinpath("frames").mkdir(parents=True, exist_ok=True)
    a.out.joinpath("calibration.json").write_text(json.dumps(doc))
    rows = ["timestamp_ns,file"]
    for i in range(0, provider.get_num_data(stream), a.every):
        image, record = provider.get_image_data_by_index(stream, i)
        name = f"{i:06d}.jpg"
        Image.fromarray(np.asarray(image.to_numpy_array())).save(a.out / "frames" / name, quality=95)
        rows.append(f"{record.capture_timestamp_ns},{name}")
    a.out.joinpath("frames", "frames.csv").write_text("\n".join(rows) + "\n")
    print(f"{len(rows) - 1} frames -> {a.out}")


if __name__ == "__main__":
    main()
