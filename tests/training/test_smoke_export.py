"""Smoke run of the navigation model's training and export (needs tests/training/requirements-training.txt,
e.g. in .venv-train; skipped where torch is not installed):

- a tiny human dataset (the synthetic Aria recording of tests/data through `aria-data aria`) and a tiny robot
  dataset (the synthetic bag through `aria-data robot`), mixed with weights;
- a few training steps with the tiny random ViT; the loss on a fixed batch goes down;
- export to the ONNX contract (names, shapes, opset 17, metadata), and onnxruntime's output equals PyTorch's
  within 1e-4 on the same inputs;
- when the navigation node's `navigation_predict` is built, its `raw` output (Rust `ort` backend, its own image
  preprocessing) equals PyTorch's within 1e-4 on a 224 x 168 PNG (no resize, so both preprocess alike).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch", reason="training needs torch (tests/training/requirements-training.txt)")
onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
DATA_TESTS = REPO / "tests" / "data"
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(DATA_TESTS))

import nav_dataset  # noqa: E402
import nav_model  # noqa: E402
import train_nav  # noqa: E402
from aria_helpers import aria_data_bin  # noqa: E402

MAX_EXPORT_ERROR = 1e-4
HUMAN_IMAGE_STRIDE = 5   # render and use every 5th frame of the synthetic recording (keeps the run short)
SMOKE_STEPS = 3
BATCH = 4
OVERFIT_STEPS = 25


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav_data")
    rec, human = root / "rec", root / "human"
    subprocess.run([sys.executable, str(DATA_TESTS / "synthetic_recording.py"), str(rec), "--frames-size", "352",
                    "--image-stride", str(HUMAN_IMAGE_STRIDE)], check=True)
    subprocess.run([aria_data_bin(), "aria", str(rec), "-o", str(human), "--frame-stride", str(HUMAN_IMAGE_STRIDE)],
                   check=True)
    pytest.importorskip("rosbags", reason="the synthetic robot bag is written with rosbags")
    import synthetic_bag
    bag_dir = root / "bag_src"
    bag_dir.mkdir()
    bag = synthetic_bag.write_bag(bag_dir)
    robot = root / "robot"
    subprocess.run([aria_data_bin(), "robot", str(bag), "-o", str(robot), "--urdf", str(bag_dir / "robot.urdf"),
                    "--goal", "target", "--frame-stride", "2"], check=True)
    return human, robot


@pytest.fixture(scope="module")
def trained(datasets, tmp_path_factory):
    human, robot = datasets
    torch.manual_seed(0)
    data = nav_dataset.MixedDataset([(human, 1.0), (robot, 2.0)])
    model = nav_model.NavigationModel(nav_model.NavModelConfig())
    losses = train_nav.train(model, data, steps=SMOKE_STEPS, batch_size=BATCH, lr=1e-3)
    path = train_nav.export_onnx(model, tmp_path_factory.mktemp("onnx") / "nav_smoke.onnx")
    return model, data, losses, path


def test_datasets_mix_human_and_robot_samples(datasets):
    human, robot = datasets
    data = nav_dataset.MixedDataset([(human, 1.0), (robot, 3.0)])
    assert [p.info.embodiment for p in data.parts] == ["human", "robot"]
    draws = list(data.sampler(4000, torch.Generator().manual_seed(1)))
    robot_share = np.mean([i >= len(data.parts[0]) for i in draws])
    assert abs(robot_share - 0.75) < 0.03, robot_share   # the weights, not the folder sizes, set the mix
    item = data[0]
    assert item["image"].shape == (3, 168, 224) and item["goal"].shape == (2,) and item["target"].shape == (10, 9)
    assert torch.all(item["goal"].abs() <= 1.0)


def test_targets_are_in_nav_camera_link_and_compose_like_the_contract(datasets):
    """The optical-frame futures of the table, turned into the contract's body frame, compose to the same
    displacement: x forward in the body is z forward in the optical frame."""
    _, robot = datasets
    s = json.loads((robot / "samples.jsonl").read_text().splitlines()[0])
    target = nav_dataset.future_to_contract(s["future"])
    c_opt, c_link = np.eye(4), np.eye(4)
    r = nav_dataset.R_LINK_OPTICAL
    for p, t in zip(s["future"], target):
        d = np.eye(4)
        d[:3, :3], d[:3, 3] = nav_dataset.quat_xyzw_to_matrix(p[3:]), p[:3]
        c_opt = c_opt @ d
        e = np.eye(4)
        rot6 = torch.tensor(t[3:])
        e[:3, :3], e[:3, 3] = nav_model.rotation_from_6d(rot6).numpy(), t[:3]
        c_link = c_link @ e
    assert np.allclose(c_link[:3, 3], r @ c_opt[:3, 3], atol=1e-9)
    assert np.allclose(c_link[:3, :3], r @ c_opt[:3, :3] @ r.T, atol=1e-9)
    assert c_link[0, 3] > 0.5   # the robot walks forward over the horizon


def test_training_reduces_the_loss_on_a_fixed_batch(datasets):
    human, robot = datasets
    torch.manual_seed(0)
    data = nav_dataset.MixedDataset([(human, 1.0), (robot, 1.0)])
    batch = torch.utils.data.default_collate([data[i] for i in range(0, len(data), max(1, len(data) // BATCH))][:BATCH])
    model = nav_model.NavigationModel(nav_model.NavModelConfig())
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(OVERFIT_STEPS):
        loss = train_nav.pose_loss(model(batch["image"], batch["goal"]), batch["target"],
                                   model.config.translation_scale_m)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert np.isfinite(losses).all()
    assert losses[-1] < 0.75 * losses[0], losses


def test_export_follows_the_contract(trained):
    _, _, losses, path = trained
    assert len(losses) == SMOKE_STEPS and np.isfinite(losses).all()
    train_nav.check_contract(path)
    proto = onnx.load(str(path))
    assert {p.key: p.value for p in proto.metadata_props}["head_nav_contract"] == "1"
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape) for i in session.get_inputs()] == [("image", [1, 3, 168, 224]), ("goal", [1, 2])]
    assert [(o.name, o.shape) for o in session.get_outputs()] == [("relative_poses", [1, 10, 9])]


def test_onnxruntime_equals_pytorch(trained):
    model, data, _, path = trained
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    inputs = [(data[i]["image"][None], data[i]["goal"][None]) for i in (0, len(data) - 1)]
    inputs.append((torch.from_numpy(rng.normal(size=(1, 3, 168, 224)).astype(np.float32)),
                   torch.tensor([[0.9, -0.7]])))
    worst = 0.0
    for image, goal in inputs:
        with torch.no_grad():
            expected = model(image, goal).numpy()
        got = session.run(None, {"image": image.numpy(), "goal": goal.numpy()})[0]
        worst = max(worst, float(np.abs(got - expected).max()))
    print(f"onnxruntime vs PyTorch: max abs difference {worst:.2e}")
    assert worst < MAX_EXPORT_ERROR


def _navigation_predict():
    sys.path.insert(0, str(REPO / "tests"))
    try:
        from harness.procs import find_executable
    except ImportError:
        return None
    return find_executable("navigation_predict")


def test_rust_onnx_backend_equals_pytorch(trained, tmp_path):
    exe = _navigation_predict()
    if exe is None:
        pytest.skip("navigation_predict is not built (cargo build --release -p navigation); "
                    "looked in $HEAD_BIN_DIR or target/{release,debug}")
    model, data, _, path = trained
    # one dataset image at the model's input size: the Rust resize is then the identity
    src = data.parts[1].root / data.parts[1].samples[0]["image"]
    with Image.open(src) as im:
        rgb = np.asarray(im.convert("RGB").resize((nav_model.IMAGE_WIDTH, nav_model.IMAGE_HEIGHT), Image.BILINEAR))
    png = tmp_path / "input.png"
    Image.fromarray(rgb).save(png)
    u, v = 150.25, 40.5
    image = nav_dataset.preprocess_image(rgb)[None]
    goal = nav_dataset.normalise_goal(u, v, nav_model.IMAGE_WIDTH, nav_model.IMAGE_HEIGHT)[None]
    with torch.no_grad():
        expected = model(image, goal).numpy()[0]
    env = dict(os.environ)
    if not env.get("ORT_DYLIB_PATH"):
        capi = Path(ort.__file__).parent / "capi"
        libs = sorted(capi.glob("libonnxruntime.so*"))
        if libs:
            env["ORT_DYLIB_PATH"] = str(libs[0])
    done = subprocess.run([str(exe), "--model", str(path), "--image", str(png), "--goal", str(u), str(v)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    raw = np.asarray(out["raw"], dtype=np.float64).reshape(nav_model.HORIZON, nav_model.POSE_DIM)
    worst = float(np.abs(raw - expected).max())
    print(f"Rust ort backend vs PyTorch: max abs difference {worst:.2e}")
    assert worst < MAX_EXPORT_ERROR


def test_backbone_loads_a_dinov2_layout_checkpoint(tmp_path):
    """A state dict in the DINOv2 hub layout (here a small random ViT at DINOv2's 37 x 37 grid) loads from a local
    file with its config inferred, and gives the same features as the model it came from."""
    torch.manual_seed(3)
    config = nav_model.BackboneConfig(embed_dim=48, depth=2, num_heads=3, pos_grid=(37, 37))
    source = nav_model.DinoV2Backbone(config)
    path = tmp_path / "dinov2_like.pth"
    torch.save({"model": source.state_dict()}, path)
    loaded = nav_model.DinoV2Backbone.from_checkpoint(path)
    assert (loaded.config.embed_dim, loaded.config.depth, loaded.config.pos_grid) == (48, 2, (37, 37))
    x = torch.randn(1, 3, 518, 518)
    with torch.no_grad():
        assert torch.allclose(loaded(x), source(x), atol=1e-6)
    model = nav_model.NavigationModel(nav_model.NavModelConfig(backbone=loaded.config), loaded)
    assert model.backbone.pos_embed.shape == (1, 1 + 12 * 16, 48)   # resampled once to the 168 x 224 grid
    assert not any(p.requires_grad for p in model.backbone.parameters())   # DINOv2 features, frozen
    bad = tmp_path / "bad.pth"
    torch.save({"cls_token": torch.zeros(1, 1, 48)}, bad)
    with pytest.raises((ValueError, KeyError)):
        nav_model.DinoV2Backbone.from_checkpoint(bad)
