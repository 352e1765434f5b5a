"""Dataset folders of `headctl data aria` (human) and `headctl data robot` as training tensors, and their mixing.

Each folder has `manifest.json` (format head-nav-samples/1: embodiment, horizon, future_step_s, robot_camera,
pose_frame = the image's optical frame) and `samples.jsonl` (image, goal_px, future = T x [tx, ty, tz, qx, qy,
qz, qw] relative to the previous pose). A sample becomes what the navigation node feeds its ONNX model
(NAV_ONNX_CONTRACT.md) and the target it should predict:
- image: resized (bilinear, no antialiasing, as OpenCV INTER_LINEAR) to 224 x 168, RGB / 255, ImageNet-normalised;
- goal: 2 u / width - 1, 2 v / height - 1 in the dataset image's pixels;
- target: [T, 9], each future pose turned from the optical frame into nav_camera_link (x forward, y left, z up):
  D_link = R_lo D_opt R_lo^T, then [t, first two rotation columns].

Mixing: `MixedDataset` draws each dataset with the given weight regardless of its size (the paper co-trains
human, robot and ADT data), through `torch.utils.data.WeightedRandomSampler`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torch.utils.data import ConcatDataset, Dataset, WeightedRandomSampler

from nav_model import HORIZON, IMAGE_HEIGHT, IMAGE_WIDTH, IMAGENET_MEAN, IMAGENET_STD

DATASET_FORMAT = "head-nav-samples/1"
#: Rotation taking optical-frame vectors (x right, y down, z forward) to nav_camera_link ones (x forward, y left,
#: z up): its columns are the optical axes in the body frame.
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def quat_xyzw_to_matrix(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def future_to_contract(future) -> np.ndarray:
    """T x [tx, ty, tz, qx, qy, qz, qw] (optical frame) -> T x 9 (nav_camera_link frame, contract layout)."""
    out = np.zeros((len(future), 9))
    for k, p in enumerate(future):
        r_opt = quat_xyzw_to_matrix(p[3:7])
        r_link = R_LINK_OPTICAL @ r_opt @ R_LINK_OPTICAL.T
        out[k, :3] = R_LINK_OPTICAL @ np.asarray(p[:3], dtype=np.float64)
        out[k, 3:6] = r_link[:, 0]
        out[k, 6:9] = r_link[:, 1]
    return out


def preprocess_image(rgb_uint8: np.ndarray) -> torch.Tensor:
    """H x W x 3 uint8 RGB -> [3, 168, 224] float32 as the contract feeds the model."""
    x = torch.from_numpy(np.ascontiguousarray(rgb_uint8)).permute(2, 0, 1)[None].float() / 255.0
    if x.shape[-2:] != (IMAGE_HEIGHT, IMAGE_WIDTH):
        x = F.interpolate(x, size=(IMAGE_HEIGHT, IMAGE_WIDTH), mode="bilinear", align_corners=False, antialias=False)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x - mean) / std)[0]


def normalise_goal(u: float, v: float, width: int, height: int) -> torch.Tensor:
    return torch.tensor([2.0 * u / width - 1.0, 2.0 * v / height - 1.0], dtype=torch.float32)


@dataclass
class DatasetInfo:
    root: Path
    embodiment: str
    horizon: int
    future_step_s: float
    width: int
    height: int


class NavSamples(Dataset):
    """One dataset folder; items are dicts image [3, 168, 224], goal [2], target [T, 9], embodiment (0 human, 1 robot)."""

    def __init__(self, root: str | Path, horizon: int = HORIZON):
        self.root = Path(root)
        manifest = json.loads((self.root / "manifest.json").read_text())
        if manifest.get("format") != DATASET_FORMAT:
            raise ValueError(f"{self.root}: manifest format {manifest.get('format')!r}, expected {DATASET_FORMAT!r}")
        if manifest["horizon"] != horizon:
            raise ValueError(f"{self.root}: horizon {manifest['horizon']}, the model predicts {horizon}")
        cam = manifest["robot_camera"]
        self.info = DatasetInfo(self.root, manifest["embodiment"], manifest["horizon"], manifest["future_step_s"],
                                cam["width"], cam["height"])
        self.samples = []
        table = self.root / manifest["table"]
        for line_no, line in enumerate(table.read_text().splitlines(), 1):
            if not line.strip():
                continue
            s = json.loads(line)
            if not s.get("image"):
                raise ValueError(f"{table}:{line_no}: sample has no image (converted with --no-images?)")
            self.samples.append(s)

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        s = self.samples[i]
        with Image.open(self.root / s["image"]) as im:
            rgb = np.asarray(im.convert("RGB"))
        return {
            "image": preprocess_image(rgb),
            "goal": normalise_goal(s["goal_px"][0], s["goal_px"][1], self.info.width, self.info.height),
            "target": torch.from_numpy(future_to_contract(s["future"])).float(),
            "embodiment": torch.tensor(0 if self.info.embodiment == "human" else 1),
        }


class MixedDataset(ConcatDataset):
    """Several dataset folders drawn with mixing weights (probability of a draw coming from each folder)."""

    def __init__(self, roots_and_weights: list[tuple[str | Path, float]], horizon: int = HORIZON):
        if not roots_and_weights:
            raise ValueError("no datasets given")
        parts = [NavSamples(root, horizon) for root, _ in roots_and_weights]
        for part, (root, w) in zip(parts, roots_and_weights):
            if len(part) == 0:
                raise ValueError(f"{root}: no samples")
            if not (w > 0 and np.isfinite(w)):
                raise ValueError(f"{root}: mixing weight must be positive, got {w}")
        super().__init__(parts)
        total = sum(w for _, w in roots_and_weights)
        self.mixing = [w / total for _, w in roots_and_weights]
        self.parts = parts

    def sampler(self, num_samples: int, generator: torch.Generator | None = None) -> WeightedRandomSampler:
        weights = torch.cat([torch.full((len(p),), m / len(p), dtype=torch.float64)
                             for p, m in zip(self.parts, self.mixing)])
        return WeightedRandomSampler(weights, num_samples=num_samples, replacement=True, generator=generator)
