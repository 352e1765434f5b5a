"""The launch files of the product (launch_configs/*.yaml) and their parameter files.

- `headctl launch FILE --print` resolves every file (with the arguments a user must give) and prints one
  command line per node: each names a built executable, or a binary of the cargo workspace not built yet,
  or (a path) a file that exists; the simulator and the Python navigation accept the arguments they get.
- Every parameter in launch_configs/params/*.yaml is declared by the node its section names.
- sim_plugin_navigation.yaml is sim.yaml with only `navigation` replaced.
- g1.yaml runs no simulator, the locomotion controller (onnx on request), and every head-pose consumer on the
  mocap topic.

Run: .venv/bin/python -m pytest tests/e2e/test_launch_configs.py (no DDS; skips what needs headctl or cargo).
"""
from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Tuple

import pytest
import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
LAUNCH = REPO / "launch_configs"
PARAMS = LAUNCH / "params"
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO / "tests" / "sim"))

G1_ARGS = ["network_interface:=enp8s0", "model_path:=/robot/policy.onnx", "normalizer_path:=/robot/normalizer.yaml",
           "nav_camera_info_url:=file:///robot/nav_camera.yaml", "head_pose_topic:=/vrpn_mocap/g1_head/pose"]
FILES = {"sim.yaml": [], "sim_plugin_navigation.yaml": [], "g1.yaml": G1_ARGS}
#: Nodes of g1.yaml that are not the project's (their parameters are theirs to check).
FOREIGN_NODES = {"reach_camera"}  # Intel's realsense2_camera
DECLARE = re.compile(r"\.(double|string|bool|int|double_array|int_array|string_array|bool_array|byte_array)"
                     r"\(\s*\"([^\"]+)\"")


@lru_cache(maxsize=None)
def workspace_bins() -> Dict[str, Path]:
    """Every binary of the cargo workspace and the source directory of its package."""
    if shutil.which("cargo") is None:
        pytest.skip("cargo is not installed")
    r = subprocess.run(["cargo", "metadata", "--no-deps", "--format-version", "1", "--offline"], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = {}
    for pkg in json.loads(r.stdout)["packages"]:
        for t in pkg["targets"]:
            if "bin" in t["kind"]:
                out[t["name"]] = Path(pkg["manifest_path"]).parent / "src"
    return out


@lru_cache(maxsize=None)
def declared_parameters(exe: str) -> Dict[str, str]:
    """name -> type of the parameters the node's package declares (`p.double("name", ...)` and friends)."""
    # What the runtime declares for every node (nodes/runtime/src/node.rs).
    names = {"use_sim_time": "bool", "lockstep": "bool", "lockstep_deadline_s": "double", "lockstep_offset_s": "double"}
    for f in workspace_bins()[exe].rglob("*.rs"):
        for kind, name in DECLARE.findall(f.read_text(encoding="utf-8")):
            names[name] = kind
    return names


def type_fits(kind: str, value) -> bool:
    """Whether a YAML value can be given to a parameter of that type (an integer is accepted for a double)."""
    scalar = {"double": (int, float), "int": (int,), "string": (str,), "bool": (bool,)}
    if kind.endswith("_array"):
        return isinstance(value, list) and all(type_fits(kind[:-6], v) for v in value)
    if kind == "byte_array":
        return isinstance(value, list)
    if isinstance(value, bool) and kind != "bool":
        return False
    return isinstance(value, scalar[kind])


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def print_nodes(headctl: Path, name: str, args: List[str]) -> Tuple[Dict[str, str], List[Tuple[str, List[str]]]]:
    r = subprocess.run([str(headctl), "launch", str(LAUNCH / name), "--print", *args], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    resolved_args, nodes = {}, []
    for line in r.stdout.splitlines():
        kind, _, rest = line.partition(" ")
        if kind == "arg":
            k, _, v = rest.partition(" = ")
            resolved_args[k] = v
        elif kind == "node":
            if rest.startswith("<"):
                program, _, tail = rest[1:].partition("> ")
            else:
                program, _, tail = rest.partition(" ")
            nodes.append((program, shlex.split(tail)))
    return resolved_args, nodes


def node_name(argv: List[str]) -> str:
    return next(a.split(":=", 1)[1] for a in argv if a.startswith("__node:="))


def ros_values(argv: List[str], flag: str) -> List[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == flag]


def params_of(argv: List[str]) -> Dict[str, str]:
    return dict(v.split(":=", 1) for v in ros_values(argv, "-p"))


def remaps_of(argv: List[str]) -> Dict[str, str]:
    return dict(v.split(":=", 1) for v in ros_values(argv, "-r") if not v.startswith("__"))


@pytest.fixture(scope="module")
def headctl_exe():
    from harness import procs

    exe = procs.find_executable("headctl")
    if exe is None:
        pytest.skip("headctl is not built (cargo build --release -p headctl)")
    return exe


@pytest.mark.parametrize("name", sorted(FILES))
def test_every_node_names_an_executable_that_exists(headctl_exe, name):
    _, nodes = print_nodes(headctl_exe, name, FILES[name])
    assert nodes, f"{name} starts no node"
    bins = workspace_bins()
    for program, argv in nodes:
        who = node_name(argv)
        if program.startswith("executable '"):
            exe = program.split("'")[1]
            if who in FOREIGN_NODES:
                continue  # a driver of a ROS 2 install, not on this machine
            assert "/" not in exe, f"{name}: node {who}: {program}"
            assert exe in bins, f"{name}: node {who}: {exe!r} is neither built nor a binary of the workspace"
        else:
            assert Path(program).is_file(), program
        for a in argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv:
            if a.endswith(".py"):  # an interpreter's script
                assert Path(a).is_file(), f"{name}: node {who}: {a} does not exist"
        for f in ros_values(argv, "--params-file"):
            assert Path(f).is_file(), f


@pytest.mark.parametrize("name", ["sim.yaml", "sim_plugin_navigation.yaml"])
def test_simulator_and_python_nodes_accept_their_arguments(headctl_exe, name):
    from headsim.node import parse_params

    import plugin_navigation

    _, nodes = print_nodes(headctl_exe, name, ["scenario:=lab_l2_chair_seat"])
    by_name = {node_name(argv): (program, argv) for program, argv in nodes}
    _, sim_argv = by_name["headsim"]
    p = parse_params(sim_argv[1:])  # after the script path
    assert (p.mode, p.scenario) == ("kinematic", "lab_l2_chair_seat")
    if name == "sim_plugin_navigation.yaml":
        program, nav_argv = by_name["navigation"]
        assert nav_argv[0].endswith("tests/e2e/plugin_navigation.py")
        a = plugin_navigation.parse_args(nav_argv[1:])
        assert a.node_name == "navigation" and a.params.use_sim_time


def test_sim_graph(headctl_exe):
    args, nodes = print_nodes(headctl_exe, "sim.yaml", [])
    assert args["scenario"] and args["mode"] == "kinematic"
    by_name = {node_name(argv): argv for _, argv in nodes}
    assert set(by_name) == {"headsim", "g1_bridge", "whole_body_controller", "point_tracker", "reaching",
                            "navigation", "arbiter"}
    for who, argv in by_name.items():
        if who != "headsim":  # the simulator is the clock
            assert params_of(argv).get("use_sim_time") == "true", who
    assert params_of(by_name["whole_body_controller"])["backend"] == "ik"
    assert params_of(by_name["navigation"])["backend"] == "geometric"
    assert params_of(by_name["point_tracker"])["backend"] == "lk"
    _, nodes = print_nodes(headctl_exe, "sim.yaml", ["use_sim_time:=false", "mode:=physics",
                                                     "controller_backend:=onnx"])
    by_name = {node_name(argv): argv for _, argv in nodes}
    assert params_of(by_name["headsim"])["mode"] == "physics"
    assert params_of(by_name["whole_body_controller"])["backend"] == "onnx"
    assert params_of(by_name["reaching"])["use_sim_time"] == "false"
    assert "operator_view" not in by_name  # the viewer relay only on request
    _, nodes = print_nodes(headctl_exe, "sim.yaml", ["operator_view:=true"])
    relay = {node_name(argv): argv for _, argv in nodes}["operator_view"]
    assert relay[0].endswith("tests/e2e/operator_view/relay.py")


def test_plugin_launch_is_sim_with_only_navigation_replaced(headctl_exe):
    # The simulator's lockstep start waits for the nodes that acknowledge; the plug-in does not, so the one
    # difference besides navigation is that list (given alike here).
    same = ["scenario:=lab_l1_stool_low", "lockstep_nodes:=g1_bridge,arbiter"]
    _, sim = print_nodes(headctl_exe, "sim.yaml", same)
    _, plug = print_nodes(headctl_exe, "sim_plugin_navigation.yaml", same)
    sim_nodes = {node_name(a): (p, a) for p, a in sim}
    plug_nodes = {node_name(a): (p, a) for p, a in plug}
    assert set(sim_nodes) == set(plug_nodes)
    for who in sim_nodes:
        if who == "navigation":
            assert sim_nodes[who] != plug_nodes[who]
            assert "plugin_navigation.py" in " ".join(plug_nodes[who][1])
        else:
            assert sim_nodes[who] == plug_nodes[who], who


def test_real_robot_graph(headctl_exe):
    r = subprocess.run([str(headctl_exe), "launch", str(LAUNCH / "g1.yaml"), "--print"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode != 0 and "network_interface" in r.stderr, "g1.yaml must not guess the robot's interface"
    _, nodes = print_nodes(headctl_exe, "g1.yaml", G1_ARGS)
    by_name = {node_name(argv): argv for _, argv in nodes}
    assert "headsim" not in by_name
    assert set(by_name) >= {"g1_bridge", "nav_camera", "reach_camera", "whole_body_controller", "point_tracker",
                            "reaching", "navigation", "arbiter"}
    wbc = params_of(by_name["whole_body_controller"])
    assert (wbc["backend"], wbc["model_path"], wbc["normalizer_path"]) == (
        "locomotion", "/robot/policy.onnx", "/robot/normalizer.yaml")
    _, nodes = print_nodes(headctl_exe, "g1.yaml", ["network_interface:=enp8s0", "controller_backend:=onnx",
                                                    *G1_ARGS[1:]])
    wbc = params_of({node_name(argv): argv for _, argv in nodes}["whole_body_controller"])
    assert wbc["backend"] == "onnx"
    _, nodes = print_nodes(headctl_exe, "g1.yaml", [a for a in G1_ARGS if not a.startswith("model_path")])
    wbc = params_of({node_name(argv): argv for _, argv in nodes}["whole_body_controller"])
    assert wbc["model_path"].endswith(".cache/g1_policy/ppo_g1_29dof.onnx"), "the fetched walking policy by default"
    assert params_of(by_name["g1_bridge"])["network_interface"] == "enp8s0"
    for who in ("g1_bridge", "whole_body_controller", "reaching", "navigation", "arbiter"):
        assert remaps_of(by_name[who]).get("localization/head_pose") == "/vrpn_mocap/g1_head/pose", who
    for who in ("reaching", "navigation", "arbiter"):  # Intel's driver has no reach_camera/camera_info
        assert remaps_of(by_name[who]).get("reach_camera/camera_info") == "reach_camera/color/camera_info", who
    for who, argv in by_name.items():
        assert params_of(argv).get("use_sim_time", "false") == "false", who
    cam = params_of(by_name["nav_camera"])
    assert (cam["camera_name"], cam["source"]) == ("nav_camera", "v4l2")
    assert remaps_of(by_name["reach_camera"]) == {
        "/reach_camera/aligned_depth_to_color/image_raw": "/reach_camera/depth/image_raw"}
    _, nodes = print_nodes(headctl_exe, "g1.yaml", G1_ARGS + ["start_reach_camera:=false"])
    assert "reach_camera" not in {node_name(a) for _, a in nodes}


def test_parameter_files_name_declared_parameters():
    bins = workspace_bins()
    launch_nodes: Dict[str, str] = {}  # node name -> executable, from every launch file
    for f in FILES:
        doc = yaml.safe_load((LAUNCH / f).read_text(encoding="utf-8"))
        for action in doc["launch"]:
            node = action.get("node")
            if node:
                launch_nodes[node.get("name", node["exec"])] = node["exec"]
    checked = 0
    for f in sorted(PARAMS.glob("*.yaml")):
        doc = yaml.safe_load(f.read_text(encoding="utf-8"))
        assert "/**" not in doc, f"{f.name}: a wildcard section reaches the simulator, which rejects unknown names"
        for section, body in doc.items():
            assert section in launch_nodes, f"{f.name}: section {section!r} names no node of the launch files"
            if section in FOREIGN_NODES:
                continue
            exe = launch_nodes[section]
            assert exe in bins, f"{f.name}: {section} runs {exe!r}, not a workspace binary"
            declared = declared_parameters(exe)
            for name, value in flatten(body["ros__parameters"]).items():
                assert name in declared, f"{f.name}: {section}.{name} is not a parameter of {exe}"
                assert type_fits(declared[name], value), f"{f.name}: {section}.{name} = {value!r} is not a {declared[name]}"
                checked += 1
    assert checked >= 20


@pytest.mark.parametrize("name", sorted(FILES))
def test_command_line_parameters_are_declared_with_their_types(headctl_exe, name):
    bins = workspace_bins()
    _, nodes = print_nodes(headctl_exe, name, FILES[name] + ["operator_view:=true"])
    checked = 0
    for program, argv in nodes:
        exe = Path(program.split("'")[1] if program.startswith("executable '") else program).name
        if exe not in bins:
            continue  # the simulator and the Python nodes check their own (test above), Intel's driver its own
        declared = declared_parameters(exe)
        for key, text in params_of(argv).items():
            assert key in declared, f"{name}: {node_name(argv)} gets -p {key}, which {exe} does not declare"
            value = yaml.safe_load(text) if text != "" else ""
            assert type_fits(declared[key], value), f"{name}: {node_name(argv)}: -p {key}:={text} is not a {declared[key]}"
            checked += 1
    assert checked >= 5
