"""Train HEAD's navigation model on `headctl data aria|robot` folders and export it to the navigation node's ONNX
contract (NAV_ONNX_CONTRACT.md: inputs image [1, 3, 168, 224] and goal [1, 2], output relative_poses [1, 10, 9],
opset 17, metadata head_nav_contract = "1").

  python tests/training/train_nav.py --data human_ds:1 --data robot_ds:2 --steps 20000 \
      --backbone-checkpoint /path/to/dinov2_vits14.pth --out nav.pt --onnx nav.onnx
  python tests/training/train_nav.py --data ds:1 --tiny-backbone --steps 5 --onnx smoke.onnx   # smoke run

`--data DIR:WEIGHT` (repeatable) gives the mixing weight of each folder (the paper co-trains human, robot and
ADT data with one shared decoder branch). Nothing is fetched from a hub: the DINOv2 weights come from a local file.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from nav_dataset import MixedDataset  # noqa: E402
from nav_model import (HORIZON, IMAGE_HEIGHT, IMAGE_WIDTH, POSE_DIM, BackboneConfig, DinoV2Backbone,  # noqa: E402
                       NavigationModel, NavModelConfig, save)

CONTRACT_METADATA = {"head_nav_contract": "1"}
ONNX_OPSET = 17
INPUT_NAMES = ["image", "goal"]
OUTPUT_NAMES = ["relative_poses"]
EXIT_BAD_PARAMETER = 2


def pose_loss(pred: torch.Tensor, target: torch.Tensor, translation_scale_m: float) -> torch.Tensor:
    """L1 on translations (in units of translation_scale_m) plus L1 on the 6D rotation columns."""
    t = (pred[..., :3] - target[..., :3]).abs().mean() / translation_scale_m
    r = (pred[..., 3:] - target[..., 3:]).abs().mean()
    return t + r


def build_model(args) -> NavigationModel:
    if args.backbone_checkpoint:
        backbone = DinoV2Backbone.from_checkpoint(args.backbone_checkpoint)
        config = NavModelConfig(backbone=backbone.config, freeze_backbone=not args.finetune_backbone)
        return NavigationModel(config, backbone)
    config = NavModelConfig(backbone=BackboneConfig.tiny(), freeze_backbone=False)
    return NavigationModel(config)


def train(model: NavigationModel, data: MixedDataset, steps: int, batch_size: int, lr: float, seed: int = 0,
          log_every: int = 10) -> list[float]:
    """Runs `steps` optimiser steps; returns the loss of each step and prints the step time."""
    generator = torch.Generator().manual_seed(seed)
    loader = DataLoader(data, batch_size=batch_size, sampler=data.sampler(steps * batch_size, generator),
                        num_workers=0, drop_last=True)
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    model.train()
    losses, step_times = [], []
    for step, batch in enumerate(loader):
        started = time.perf_counter()
        pred = model(batch["image"], batch["goal"])
        loss = pose_loss(pred, batch["target"], model.config.translation_scale_m)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        step_times.append(time.perf_counter() - started)
        losses.append(float(loss))
        if log_every and (step % log_every == 0 or step == steps - 1):
            print(f"step {step}: loss {losses[-1]:.4f} ({step_times[-1] * 1e3:.0f} ms)", flush=True)
    if step_times:
        print(f"{len(step_times)} steps, batch {batch_size}: mean step {sum(step_times) / len(step_times) * 1e3:.0f} ms "
              f"(forward + backward + update, data loading excluded)", flush=True)
    model.eval()
    return losses


def export_onnx(model: NavigationModel, path: str | Path) -> Path:
    """Writes the contract's ONNX file (batch 1, every shape static, as the node runs it) with its metadata, and
    checks it (the TorchScript-based exporter: it needs no onnxscript and gives one static graph)."""
    import onnx
    path = Path(path)
    model.eval()
    image = torch.zeros(1, 3, IMAGE_HEIGHT, IMAGE_WIDTH)
    goal = torch.zeros(1, 2)
    with torch.no_grad():
        torch.onnx.export(model, (image, goal), str(path), input_names=INPUT_NAMES, output_names=OUTPUT_NAMES,
                          opset_version=ONNX_OPSET, dynamo=False)
    proto = onnx.load(str(path))
    onnx.helper.set_model_props(proto, CONTRACT_METADATA)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    check_contract(path)
    return path


def check_contract(path: str | Path) -> None:
    """Raises when the file does not have the contract's names, shapes, opset and metadata."""
    import onnx
    proto = onnx.load(str(path))

    def dims(value_info):
        return [d.dim_value if d.HasField("dim_value") else d.dim_param for d in value_info.type.tensor_type.shape.dim]

    inputs = {i.name: dims(i) for i in proto.graph.input}
    outputs = {o.name: dims(o) for o in proto.graph.output}
    expected_in = {"image": [3, IMAGE_HEIGHT, IMAGE_WIDTH], "goal": [2]}
    # the batch dimension is 1 or symbolic (the contract allows a dynamic batch)
    batch_ok = all(v and (v[0] == 1 or isinstance(v[0], str)) for v in list(inputs.values()) + list(outputs.values()))
    if not batch_ok or set(inputs) != set(expected_in) or any(inputs[k][1:] != v for k, v in expected_in.items()):
        raise ValueError(f"{path}: inputs {inputs}, contract image [1, 3, 168, 224], goal [1, 2]")
    if list(outputs) != OUTPUT_NAMES or outputs["relative_poses"][1:] != [HORIZON, POSE_DIM]:
        raise ValueError(f"{path}: outputs {outputs}, contract relative_poses [1, {HORIZON}, {POSE_DIM}]")
    for i in list(proto.graph.input) + list(proto.graph.output):
        if i.type.tensor_type.elem_type != onnx.TensorProto.FLOAT:
            raise ValueError(f"{path}: {i.name} is not float32")
    opset = {o.domain: o.version for o in proto.opset_import}.get("", None)
    if opset != ONNX_OPSET:
        raise ValueError(f"{path}: opset {opset}, contract {ONNX_OPSET}")
    props = {p.key: p.value for p in proto.metadata_props}
    if props.get("head_nav_contract") != CONTRACT_METADATA["head_nav_contract"]:
        raise ValueError(f"{path}: metadata head_nav_contract {props.get('head_nav_contract')!r}")


def parse_data(values: list[str]) -> list[tuple[Path, float]]:
    out = []
    for v in values:
        root, _, weight = v.rpartition(":")
        if not root:
            root, weight = weight, "1"
        try:
            w = float(weight)
        except ValueError:
            raise SystemExit(f"--data {v}: weight {weight!r} is not a number")
        out.append((Path(root), w))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", action="append", required=True, help="DIR[:WEIGHT], repeatable (mixing weights)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    backbone = ap.add_mutually_exclusive_group(required=True)
    backbone.add_argument("--backbone-checkpoint", type=Path, help="local DINOv2 ViT state dict (.pth)")
    backbone.add_argument("--tiny-backbone", action="store_true", help="small random ViT (smoke runs)")
    ap.add_argument("--finetune-backbone", action="store_true", help="train the DINOv2 weights too")
    ap.add_argument("--out", type=Path, help="checkpoint to write (config + state dict)")
    ap.add_argument("--onnx", type=Path, help="ONNX file to export (the navigation node's contract)")
    args = ap.parse_args(argv)
    for name in ("steps", "batch_size"):
        if getattr(args, name) < 1:
            print(f"parameter {name} must be at least 1, got {getattr(args, name)}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
    if not (args.lr > 0):
        print(f"parameter lr must be positive, got {args.lr}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    torch.manual_seed(args.seed)
    data = MixedDataset(parse_data(args.data))
    print(f"{len(data)} samples from {len(data.parts)} folder(s), mixing {[round(m, 3) for m in data.mixing]}")
    model = build_model(args)
    train(model, data, args.steps, args.batch_size, args.lr, args.seed)
    if args.out:
        save(model, args.out)
    if args.onnx:
        export_onnx(model, args.onnx)
        print(f"exported {args.onnx}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
