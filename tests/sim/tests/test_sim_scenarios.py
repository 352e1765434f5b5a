"""The 24 trial files: complete, reproducible, and each start pose clear of walls and furniture."""
from __future__ import annotations

import itertools

import pytest

from headsim import model as M
from headsim import scenario as S

ROBOT_CLEARANCE_M = 0.3


def test_twenty_four_trials_cover_rooms_layouts_and_heights():
    trials = S.load_all()
    assert len(trials) == 24
    assert len({t.name for t in trials}) == 24
    for room, layout in itertools.product(("lab", "kitchen"), ("layout_1", "layout_2", "layout_3")):
        group = [t for t in trials if (t.room, t.layout) == (room, layout)]
        assert len(group) == 4, (room, layout)
        targets = {t.name: t for t in M.layout_targets(M.load_room(room), layout)}
        heights = sorted(targets[t.target].pos[2] for t in group)
        assert heights[0] < 0.7 and heights[-1] > 1.3, f"{room}/{layout}: heights {heights}"  # stool … high shelf
        assert len({t.target for t in group}) == 4


@pytest.mark.parametrize("name", S.names())
def test_start_pose_is_clear(name):
    trial = S.load(name)
    room = M.load_room(trial.room)
    furniture = [M.parse_furniture(f) for f in room.layout(trial.layout)["furniture"]]
    xy = (trial.start_pose.x, trial.start_pose.y)
    half = [s / 2 - ROBOT_CLEARANCE_M for s in room.size_m]
    assert abs(xy[0]) <= half[0] and abs(xy[1]) <= half[1]
    for f in furniture:
        assert M.footprint_distance(f, xy) >= ROBOT_CLEARANCE_M, f"start pose within reach of {f.name}"


def test_bad_scenario_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nroom: lab\n")
    with pytest.raises(S.ScenarioError, match="bad scenario"):
        S.load(str(bad))
    with pytest.raises(S.ScenarioError, match="no scenario"):
        S.load("no_such_trial")
