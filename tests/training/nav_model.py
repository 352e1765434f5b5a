"""HEAD's navigation model (paper Sec. 3.3): DINOv2-style ViT image features, the goal pixel with a Fourier
positional embedding, and a transformer decoder predicting T future camera poses, each relative to the
previous one, in the ONNX contract's parameterisation (notes: NAV_ONNX_CONTRACT.md):
[tx, ty, tz, r00, r10, r20, r01, r11, r21] in the previous pose's nav_camera_link frame (x forward, y left, z up).

One decoder branch serves human and robot data alike (the paper's shared branch).

The backbone keeps the parameter names of the public DINOv2 ViTs (cls_token, pos_embed, patch_embed.proj,
blocks.N.{norm1, attn.qkv, attn.proj, ls1.gamma, norm2, mlp.fc1, mlp.fc2, ls2.gamma}, norm, mask_token), so a
ViT-S/14 checkpoint saved as a plain state dict loads from a local path with `DinoV2Backbone.from_checkpoint`
(nothing is fetched from a hub). Its position embedding is resampled once to the input's patch grid, so the
exported graph has no resize in it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

HORIZON = 10
POSE_DIM = 9
IMAGE_HEIGHT, IMAGE_WIDTH = 168, 224
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: Identity rotation's first two columns: the rotation outputs start there, so an untrained model predicts
#: "stay" rather than a degenerate 6D vector.
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


@dataclass
class BackboneConfig:
    embed_dim: int = 384
    depth: int = 12
    num_heads: int = 6
    patch_size: int = 14
    mlp_ratio: float = 4.0
    #: Patch grid of the stored position embedding (DINOv2 is trained at 518 px: 37 x 37).
    pos_grid: tuple[int, int] = (37, 37)
    layerscale_init: float = 1e-5

    @staticmethod
    def vit_small() -> "BackboneConfig":
        return BackboneConfig()

    @staticmethod
    def tiny() -> "BackboneConfig":
        """A small randomly initialised ViT for smoke runs."""
        return BackboneConfig(embed_dim=64, depth=2, num_heads=4, pos_grid=(IMAGE_HEIGHT // 14, IMAGE_WIDTH // 14))


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        attn = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(d // self.num_heads))
        x = (attn.softmax(dim=-1) @ v).transpose(1, 2).reshape(b, n, d)
        return self.proj(x)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class LayerScale(nn.Module):
    def __init__(self, dim: int, init: float):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x):
        return x * self.gamma


class Block(nn.Module):
    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, layerscale_init: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.ls1 = LayerScale(dim, layerscale_init)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.ls2 = LayerScale(dim, layerscale_init)

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)


class DinoV2Backbone(nn.Module):
    """A DINOv2-layout ViT returning all tokens ([cls, patches...]) after the final norm."""

    def __init__(self, config: BackboneConfig):
        super().__init__()
        self.config = config
        d = config.embed_dim
        self.patch_embed = PatchEmbed(config.patch_size, d)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, d))
        gh, gw = config.pos_grid
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + gh * gw, d))
        self.mask_token = nn.Parameter(torch.zeros(1, d))   # unused at inference; kept for checkpoint names
        self.blocks = nn.ModuleList(
            Block(d, config.num_heads, config.mlp_ratio, config.layerscale_init) for _ in range(config.depth))
        self.norm = nn.LayerNorm(d, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        self.apply(_init_linear)

    @classmethod
    def from_checkpoint(cls, path: str | Path, config: BackboneConfig | None = None) -> "DinoV2Backbone":
        """Loads a DINOv2 state dict (`torch.save(model.state_dict())` of a hub ViT, or a dict with a `model` or
        `state_dict` key) from a local file. The config is inferred from the weights when not given."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        for key in ("model", "state_dict", "teacher"):
            if isinstance(state, dict) and key in state and isinstance(state[key], dict):
                state = state[key]
        state = {k.removeprefix("backbone.").removeprefix("module."): v for k, v in state.items()}
        if config is None:
            config = infer_backbone_config(state)
        model = cls(config)
        missing, unexpected = model.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(f"{path}: checkpoint does not fit the DINOv2 layout: missing {missing}, "
                             f"unexpected {unexpected}")
        return model

    def adapt_to_grid(self, grid: tuple[int, int]) -> None:
        """Resamples the stored position embedding (bicubic, as DINOv2 does) to the input's patch grid once."""
        if tuple(grid) == tuple(self.config.pos_grid):
            return
        gh, gw = self.config.pos_grid
        cls_pos, patch_pos = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        patch_pos = patch_pos.reshape(1, gh, gw, -1).permute(0, 3, 1, 2)
        patch_pos = F.interpolate(patch_pos, size=tuple(grid), mode="bicubic", align_corners=False)
        patch_pos = patch_pos.permute(0, 2, 3, 1).reshape(1, grid[0] * grid[1], -1)
        self.pos_embed = nn.Parameter(torch.cat([cls_pos, patch_pos], dim=1).detach())
        self.config.pos_grid = tuple(grid)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed(image)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], dim=1) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


def infer_backbone_config(state: dict) -> BackboneConfig:
    d = state["cls_token"].shape[-1]
    depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
    patch = state["patch_embed.proj.weight"].shape[-1]
    n = state["pos_embed"].shape[1] - 1
    side = int(round(math.sqrt(n)))
    heads = {384: 6, 768: 12, 1024: 16, 1536: 24}.get(d, max(1, d // 64))
    hidden = state["blocks.0.mlp.fc1.weight"].shape[0]
    return BackboneConfig(embed_dim=d, depth=depth, num_heads=heads, patch_size=patch, mlp_ratio=hidden / d,
                          pos_grid=(side, n // side))


def _init_linear(m):
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)


class FourierGoalEmbedding(nn.Module):
    """g in [-1, 1]^2 -> [g, sin(2^k pi g), cos(2^k pi g)] (k < num_frequencies) -> linear to the model width."""

    def __init__(self, num_frequencies: int, dim: int):
        super().__init__()
        self.register_buffer("frequencies", (2.0 ** torch.arange(num_frequencies)) * math.pi, persistent=False)
        self.proj = nn.Linear(2 + 4 * num_frequencies, dim)

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        angles = goal[:, :, None] * self.frequencies          # [B, 2, F]
        features = torch.cat([goal, angles.sin().flatten(1), angles.cos().flatten(1)], dim=1)
        return self.proj(features)


class CrossBlock(nn.Module):
    """Pre-norm transformer decoder layer: self-attention over the queries, cross-attention to the memory, MLP."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.num_heads = num_heads
        self.norm1 = nn.LayerNorm(dim)
        self.self_attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim)
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.cross_proj = nn.Linear(dim, dim)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def cross(self, x, memory):
        b, n, d = x.shape
        h = self.num_heads
        q = self.q(x).reshape(b, n, h, d // h).transpose(1, 2)
        kv = self.kv(memory).reshape(b, memory.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        attn = (q @ kv[0].transpose(-2, -1)) * (1.0 / math.sqrt(d // h))
        return self.cross_proj((attn.softmax(dim=-1) @ kv[1]).transpose(1, 2).reshape(b, n, d))

    def forward(self, x, memory):
        x = x + self.self_attn(self.norm1(x))
        x = x + self.cross(self.norm2(x), memory)
        return x + self.mlp(self.norm3(x))


@dataclass
class NavModelConfig:
    backbone: BackboneConfig = field(default_factory=BackboneConfig.tiny)
    decoder_dim: int = 128
    decoder_depth: int = 2
    decoder_heads: int = 4
    goal_frequencies: int = 8
    horizon: int = HORIZON
    #: Freeze the image backbone (DINOv2 features as the paper uses them).
    freeze_backbone: bool = True
    #: Scale of the translation outputs (m): the head predicts t / translation_scale_m.
    translation_scale_m: float = 0.1

    def to_dict(self):
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "NavModelConfig":
        d = dict(d)
        b = dict(d.pop("backbone"))
        b["pos_grid"] = tuple(b["pos_grid"])
        return NavModelConfig(backbone=BackboneConfig(**b), **d)


class NavigationModel(nn.Module):
    """image [B, 3, 168, 224] (ImageNet-normalised RGB), goal [B, 2] in [-1, 1] -> relative_poses [B, T, 9]."""

    def __init__(self, config: NavModelConfig, backbone: DinoV2Backbone | None = None):
        super().__init__()
        self.config = config
        self.backbone = backbone if backbone is not None else DinoV2Backbone(config.backbone)
        self.backbone.adapt_to_grid((IMAGE_HEIGHT // self.backbone.config.patch_size,
                                     IMAGE_WIDTH // self.backbone.config.patch_size))
        config.backbone = self.backbone.config
        if config.freeze_backbone:
            for p in self.backbone.parameters():
                p.requires_grad_(False)
        d = config.decoder_dim
        self.feature_proj = nn.Linear(self.backbone.config.embed_dim, d)
        self.goal_embed = FourierGoalEmbedding(config.goal_frequencies, d)
        self.queries = nn.Parameter(torch.randn(1, config.horizon, d) * 0.02)
        self.blocks = nn.ModuleList(CrossBlock(d, config.decoder_heads) for _ in range(config.decoder_depth))
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, POSE_DIM)
        self.register_buffer("output_scale", torch.tensor([config.translation_scale_m] * 3 + [1.0] * 6),
                             persistent=False)
        for m in [self.feature_proj, self.goal_embed, self.blocks, self.head]:
            m.apply(_init_linear)
        with torch.no_grad():
            self.head.weight.mul_(0.1)
            self.head.bias.copy_(torch.tensor((0.0, 0.0, 0.0) + IDENTITY_6D))

    def forward(self, image: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        features = self.feature_proj(self.backbone(image))                 # [B, 1 + patches, d]
        goal_token = self.goal_embed(goal)[:, None, :]                     # [B, 1, d]
        memory = torch.cat([features, goal_token], dim=1)                  # the goal appended to the features
        x = self.queries + goal_token                                       # [B, T, d]
        for block in self.blocks:
            x = block(x, memory)
        return self.head(self.norm(x)) * self.output_scale


def rotation_from_6d(r6: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt of [a1 (3), a2 (3)] columns -> rotation matrices [..., 3, 3] (as the consumer does)."""
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    c1 = F.normalize(a1, dim=-1)
    c2 = F.normalize(a2 - (c1 * a2).sum(-1, keepdim=True) * c1, dim=-1)
    c3 = torch.cross(c1, c2, dim=-1)
    return torch.stack([c1, c2, c3], dim=-1)


def save(model: NavigationModel, path: str | Path) -> None:
    torch.save({"config": model.config.to_dict(), "state_dict": model.state_dict()}, path)


def load(path: str | Path) -> NavigationModel:
    blob = torch.load(path, map_location="cpu", weights_only=True)
    config = NavModelConfig.from_dict(blob["config"])
    model = NavigationModel(config)
    model.load_state_dict(blob["state_dict"])
    return model
