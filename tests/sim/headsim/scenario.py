"""Trial files: tests/sim/scenarios/<name>.yaml, one per (room, layout, target), 24 in all.

A trial names its room and layout (tests/sim/scenes/<room>.yaml), the target to deliver a hand to, and the seeded
start pose of the pelvis (x, y on the floor, yaw) from which the target is visible in the first navigation image
(checked when the file is made by scripts/make_scenarios.py and again by tests/test_scenarios.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from .model import SIM_DIR

SCENARIO_DIR = SIM_DIR / "scenarios"
SUCCESS_RADIUS_M = 0.10  # DESIGN.md: a hand within 0.10 m of the target
DEFAULT_TIME_BUDGET_S = 90.0


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class StartPose:
    x: float
    y: float
    yaw_deg: float

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


@dataclass(frozen=True)
class Scenario:
    name: str
    room: str
    layout: str
    target: str
    seed: int
    start_pose: StartPose
    time_budget_s: float = DEFAULT_TIME_BUDGET_S
    success_radius_m: float = SUCCESS_RADIUS_M

    def to_yaml(self) -> str:
        doc = {"name": self.name, "room": self.room, "layout": self.layout, "target": self.target,
               "seed": self.seed,
               "start_pose": {"x": round(self.start_pose.x, 4), "y": round(self.start_pose.y, 4),
                              "yaw_deg": round(self.start_pose.yaw_deg, 2)},
               "time_budget_s": self.time_budget_s, "success_radius_m": self.success_radius_m}
        return yaml.safe_dump(doc, sort_keys=False)


def parse(doc: dict, origin: str = "<scenario>") -> Scenario:
    try:
        sp = doc["start_pose"]
        return Scenario(name=str(doc["name"]), room=str(doc["room"]), layout=str(doc["layout"]),
                        target=str(doc["target"]), seed=int(doc["seed"]),
                        start_pose=StartPose(float(sp["x"]), float(sp["y"]), float(sp["yaw_deg"])),
                        time_budget_s=float(doc.get("time_budget_s", DEFAULT_TIME_BUDGET_S)),
                        success_radius_m=float(doc.get("success_radius_m", SUCCESS_RADIUS_M)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{origin}: bad scenario ({exc!r})") from exc


def load(name_or_path: str) -> Scenario:
    """A trial by name (`lab_l1_stool_low`) or by path to its YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ScenarioError(f"no scenario {name_or_path!r} (looked for {path}); known: {', '.join(names())}")
    return parse(yaml.safe_load(path.read_text()), str(path))


def names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_all() -> list[Scenario]:
    return [load(n) for n in names()]


def for_layout(room: str, layout: str, start: StartPose | None = None) -> Scenario:
    """An ad-hoc trial without a target (for tools that only need the furniture)."""
    return Scenario(name=f"{room}_{layout}", room=room, layout=layout, target="", seed=0,
                    start_pose=start or StartPose(0.0, 0.0, 0.0))
