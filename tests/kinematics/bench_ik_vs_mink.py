#!/usr/bin/env python3
"""IK benchmark: the Rust `ik` crate (through `head-kinematics ik`) against mink on the same G1, the same
seeded 200 reach problems (ik_problems.py), the same tasks, costs, limits and stopping rule.

Run: .venv/bin/python tests/kinematics/bench_ik_vs_mink.py [--problems-out FILE]
Prints a per-category table and the median solve-time ratio mink / Rust. Exit 1 if any joint limit is violated.
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import kin_common as kc  # noqa: E402
import ik_problems  # noqa: E402

import mink  # noqa: E402
import mujoco  # noqa: E402

LIMIT_SLACK_RAD = 1e-9


def mujoco_g1():
    spec = mujoco.MjSpec.from_file(str(kc.G1_URDF))
    spec.body("pelvis").add_freejoint()
    return spec.compile()


def qpos_address(model):
    return {name: model.jnt_qposadr[model.joint(name).id] for name in kc.G1_MOTOR_JOINT_NAMES}


def set_state(model, data, problem, adr):
    base = problem["start"]["base"]
    x, y, z, w = base["orientation"]
    q = np.zeros(model.nq)
    q[0:3] = base["position"]
    q[3:7] = [w, x, y, z]  # MuJoCo free joint: wxyz
    for name, value in problem["start"]["joints"].items():
        q[adr[name]] = value
    return q


def orientation_error(rotation, target_rotation):
    r = rotation @ target_rotation.T
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))
    return float(angle)


def solve_with_mink(model, problem, adr):
    o = problem["options"]
    configuration = mink.Configuration(model)
    configuration.update(set_state(model, None, problem, adr))
    tasks = []
    goals = []
    for t in problem["targets"]:
        oriented = "orientation" in t
        task = mink.FrameTask(t["frame"], "body", position_cost=t["position_cost"],
                              orientation_cost=t["orientation_cost"] if oriented else 0.0,
                              lm_damping=problem["lm_damping"])
        x, y, z, w = t.get("orientation", [0, 0, 0, 1])
        target = mink.SE3.from_rotation_and_translation(mink.SO3(np.array([w, x, y, z])), np.array(t["position"]))
        task.set_target(target)
        tasks.append(task)
        goals.append((t["frame"], np.array(t["position"]), target.rotation().as_matrix(), oriented))
    for h in problem["hold"]:
        task = mink.FrameTask(h["frame"], "body", position_cost=h["position_cost"],
                              orientation_cost=h["orientation_cost"], lm_damping=problem["lm_damping"])
        task.set_target_from_configuration(configuration)
        tasks.append(task)
    limits = [mink.ConfigurationLimit(model, gain=0.95)]

    def residuals(cfg):
        p_res, o_res = 0.0, 0.0
        for frame, position, rotation, oriented in goals:
            pose = cfg.get_transform_frame_to_world(frame, "body")
            p_res = max(p_res, float(np.linalg.norm(pose.translation() - position)))
            if oriented:
                o_res = max(o_res, orientation_error(pose.rotation().as_matrix(), rotation))
        return p_res, o_res

    def score(cfg):
        # Total weighted task error, as the Rust loop: sum of ||cost * error||^2 over every task.
        return sum(float(np.sum((np.asarray(t.cost) * t.compute_error(cfg)) ** 2)) for t in tasks)

    def converged(r):
        return r[0] <= o["position_tolerance_m"] and r[1] <= o["orientation_tolerance_rad"]

    started = time.perf_counter()
    best_r = residuals(configuration)
    best_q = configuration.q.copy()
    best_s = score(configuration)
    history = [best_s]
    status, iterations = "max_iterations", 0
    if converged(best_r):
        status = "converged"
    while status == "max_iterations" and iterations < o["max_iterations"]:
        velocity = mink.solve_ik(configuration, tasks, o["dt_s"], "daqp", damping=o["damping"], limits=limits)
        configuration.integrate_inplace(velocity, o["dt_s"])
        iterations += 1
        r = residuals(configuration)
        if converged(r):
            best_r, best_q = r, configuration.q.copy()
            status = "converged"
            break
        s = score(configuration)
        if s < best_s:
            best_s, best_r, best_q = s, r, configuration.q.copy()
        history.append(best_s)
        if len(history) > o["stall_iterations"]:
            before = history[-1 - o["stall_iterations"]]
            if before - best_s <= o["stall_improvement"] * before:
                status = "unreachable"
                break
    elapsed = time.perf_counter() - started
    joints = {name: float(best_q[adr[name]]) for name in kc.G1_MOTOR_JOINT_NAMES}
    w, x, y, z = best_q[3:7]
    return {"base_position": best_q[0:3].tolist(), "base_xyzw": [x, y, z, w], "status": status, "position_residual_m": best_r[0], "orientation_residual_rad": best_r[1],
            "iterations": iterations, "solve_time_s": elapsed, "joints": joints}


def within(joints, lower, upper):
    values = np.array([joints[n] for n in kc.G1_MOTOR_JOINT_NAMES])
    return bool(np.all(values >= lower - LIMIT_SLACK_RAD) and np.all(values <= upper + LIMIT_SLACK_RAD))


def summarise(rows):
    reach = [r for r in rows if r["category"].startswith("reach")]
    far = [r for r in rows if r["category"].startswith("far")]
    ok_reach = sum(r["status"] == "converged" for r in reach)
    ok_far = sum(r["status"] == "unreachable" for r in far)
    return ok_reach, len(reach), ok_far, len(far)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems-out", type=Path, help="also write the problem set as JSON lines")
    args = parser.parse_args()

    model = mujoco_g1()
    data = mujoco.MjData(model)
    adr = qpos_address(model)
    lower = np.array([model.jnt_range[model.joint(n).id][0] for n in kc.G1_MOTOR_JOINT_NAMES])
    upper = np.array([model.jnt_range[model.joint(n).id][1] for n in kc.G1_MOTOR_JOINT_NAMES])

    def fk_site(q29, frame):
        qpos = np.zeros(model.nq)
        qpos[0:3] = ik_problems.PELVIS_START
        qpos[3] = 1.0
        for name, v in zip(kc.G1_MOTOR_JOINT_NAMES, q29):
            qpos[adr[name]] = v
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        body = model.body(frame).id
        w, x, y, z = data.xquat[body]
        return data.xpos[body].copy(), np.array([x, y, z, w])

    problems = ik_problems.generate(lower, upper, fk_site)
    if args.problems_out:
        args.problems_out.write_text("".join(json.dumps(p) + "\n" for p in problems))

    code, rust_answers, stderr = kc.run_cli("ik", kc.G1_URDF, problems)
    if code != 0 or len(rust_answers) != len(problems):
        sys.exit(f"head-kinematics ik failed ({code}): {stderr}")
    mink_answers = [solve_with_mink(model, p, adr) for p in problems]

    def feet_drift_m(problem, joints, base_position, base_xyzw):
        """Largest displacement of a foot from its start (the held frames trade against the goal)."""
        def feet(position, xyzw, joint_map):
            qpos = np.zeros(model.nq)
            qpos[0:3] = position
            x, y, z, w = xyzw
            qpos[3:7] = [w, x, y, z]
            for name, v in joint_map.items():
                qpos[adr[name]] = v
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            return [data.xpos[model.body(f).id].copy() for f in ("left_ankle_roll_link", "right_ankle_roll_link")]
        start = problem["start"]
        before = feet(start["base"]["position"], start["base"]["orientation"], start["joints"])
        after = feet(base_position, base_xyzw, joints)
        return max(float(np.linalg.norm(a - b)) for a, b in zip(after, before))

    def pelvis_drift_m(problem, base_position):
        return float(np.linalg.norm(np.array(base_position) - np.array(problem["start"]["base"]["position"])))

    violations = 0
    rows = {"rust": [], "mink": []}
    for p, r, m in zip(problems, rust_answers, mink_answers):
        category = p["id"].rsplit("-", 1)[0]
        if not (r["within_limits"] and within(r["solution"]["joints"], lower, upper)):
            violations += 1
            print(f"JOINT LIMIT VIOLATED by rust on {p['id']}")
        if not within(m["joints"], lower, upper):
            violations += 1
            print(f"JOINT LIMIT VIOLATED by mink on {p['id']}")
        base = r["solution"]["base"]
        r["feet_drift_m"] = feet_drift_m(p, r["solution"]["joints"], base["position"], base["orientation"])
        m["feet_drift_m"] = feet_drift_m(p, m["joints"], m["base_position"], m["base_xyzw"])
        r["pelvis_drift_m"] = pelvis_drift_m(p, base["position"])
        m["pelvis_drift_m"] = pelvis_drift_m(p, m["base_position"])
        for name, a in (("rust", r), ("mink", m)):
            rows[name].append({"category": category, **{k: a[k] for k in ("feet_drift_m", "pelvis_drift_m",
                "status", "position_residual_m", "orientation_residual_rad", "iterations", "solve_time_s")}})

    print(f"G1 reach benchmark: {len(problems)} problems (seed {ik_problems.SEED}); mink {mink.__version__ if hasattr(mink, '__version__') else ''} with daqp")
    header = f"{'category':<15}{'solver':<6}{'success':>9}{'pos err med/max (mm)':>24}{'ori err med/max (rad)':>24}{'feet/pelvis drift med (mm)':>28}{'iters med':>10}{'time med (ms)':>15}"
    print(header)
    print("-" * len(header))
    for category in ik_problems.CATEGORIES:
        for name in ("rust", "mink"):
            sel = [x for x in rows[name] if x["category"] == category]
            wanted = "converged" if category.startswith("reach") else "unreachable"
            ok = sum(x["status"] == wanted for x in sel)
            pe = [x["position_residual_m"] * 1e3 for x in sel]
            oe = [x["orientation_residual_rad"] for x in sel]
            it = [x["iterations"] for x in sel]
            tm = [x["solve_time_s"] * 1e3 for x in sel]
            fd = [x["feet_drift_m"] * 1e3 for x in sel]
            pd = [x["pelvis_drift_m"] * 1e3 for x in sel]
            print(f"{category:<15}{name:<6}{ok:>5}/{len(sel):<3}{statistics.median(pe):>12.3f}/{max(pe):<11.3f}"
                  f"{statistics.median(oe):>12.4f}/{max(oe):<11.4f}{statistics.median(fd):>18.1f}/{statistics.median(pd):<9.1f}{statistics.median(it):>10.0f}{statistics.median(tm):>15.3f}")
    print("success: reach_* = converged within tolerance; far_* = reported unreachable (residual = best-effort miss)")
    for name in ("rust", "mink"):
        ok_reach, n_reach, ok_far, n_far = summarise(rows[name])
        print(f"{name}: reachable converged {ok_reach}/{n_reach}, unreachable detected {ok_far}/{n_far}")
    rust_median = statistics.median(x["solve_time_s"] for x in rows["rust"])
    mink_median = statistics.median(x["solve_time_s"] for x in rows["mink"])
    print(f"median solve time: rust {rust_median * 1e3:.3f} ms, mink {mink_median * 1e3:.3f} ms, "
          f"ratio mink/rust = {mink_median / rust_median:.1f}x")
    per_iter_rust = sum(x["solve_time_s"] for x in rows["rust"]) / max(1, sum(x["iterations"] for x in rows["rust"]))
    per_iter_mink = sum(x["solve_time_s"] for x in rows["mink"]) / max(1, sum(x["iterations"] for x in rows["mink"]))
    print(f"time per iteration: rust {per_iter_rust * 1e6:.1f} us, mink {per_iter_mink * 1e6:.1f} us")
    print(f"joint limit violations: {violations}")
    sys.exit(1 if violations else 0)


if __name__ == "__main__":
    main()
