#!/usr/bin/env python3
"""IK benchmark in mink's own setup: the Rust `ik` crate (through `head-kinematics ik`, its defaults) against
mink 1.3 (its defaults, and with posture gain 0.2) on the seeded fixed-base G1 problem set of
fixed_base_problems.py, all in one run. Every answer is re-checked here with MuJoCo's FK and the URDF limits;
a solver's "converged" counts only when that check agrees (else it is a false success).

Run: .venv/bin/python tests/kinematics/bench_ik_fixed_base.py [--seed N] [--problems-out FILE] [--json-out FILE]
Prints the table of issue #21 and the median-time ratio mink / Rust. Exit 1 on a joint-limit violation
or a false success.
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import fixed_base_problems as fbp  # noqa: E402
import kin_common as kc  # noqa: E402

import mink  # noqa: E402

G1 = fbp.MujocoG1
quaternion_angle = fbp.quaternion_angle
RECHECK_SLACK = fbp.RECHECK_SLACK

def solve_with_mink(g1, problem, posture_gain):
    start = np.array([problem["start"]["joints"][n] for n in kc.G1_MOTOR_JOINT_NAMES])
    (target,) = problem["targets"]
    o = problem["options"]
    configuration = mink.Configuration(g1.model)
    configuration.update(g1.qpos(start))
    oriented = "orientation" in target
    goal = mink.FrameTask(target["frame"], "body", position_cost=target["position_cost"],
                          orientation_cost=target["orientation_cost"] if oriented else 0.0)
    x, y, z, w = target.get("orientation", [0, 0, 0, 1])
    goal.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(np.array([w, x, y, z])),
                                                           np.array(target["position"])))
    posture = mink.PostureTask(g1.model, cost=problem["posture_cost"], gain=posture_gain)
    posture.set_target(g1.qpos(start))
    tasks = [goal, posture]
    limits = [mink.ConfigurationLimit(g1.model, gain=0.95)]
    body = g1.model.body(target["frame"]).id
    target_position = np.array(target["position"])
    target_quat = np.array(target.get("orientation", [0, 0, 0, 1]))

    def converged():
        # mink's own data after update(): the same FK it solves with.
        p_err = np.linalg.norm(configuration.data.xpos[body] - target_position)
        if p_err > o["position_tolerance_m"]:
            return False
        if not oriented:
            return True
        w_, x_, y_, z_ = configuration.data.xquat[body]
        return quaternion_angle(np.array([x_, y_, z_, w_]), target_quat) <= o["orientation_tolerance_rad"]

    started = time.perf_counter()
    iterations, status = 0, "max_iterations"
    if converged():
        status = "converged"
    while status != "converged" and iterations < o["max_iterations"]:
        velocity = mink.solve_ik(configuration, tasks, 1.0, "daqp", limits=limits)
        configuration.integrate_inplace(velocity, 1.0)
        iterations += 1
        if converged():
            status = "converged"
    elapsed = time.perf_counter() - started
    q = configuration.q[g1.adr]
    return {"status": status, "iterations": iterations, "solve_time_s": elapsed, "q": q}


def rust_answers(problems):
    code, answers, stderr = kc.run_cli("ik", kc.G1_URDF, [fbp.cli_line(p) for p in problems])
    if code != 0 or len(answers) != len(problems):
        sys.exit(f"head-kinematics ik failed ({code}): {stderr}")
    out = []
    for a in answers:
        q = np.array([a["solution"]["joints"][n] for n in kc.G1_MOTOR_JOINT_NAMES])
        out.append({"status": a["status"], "iterations": a["iterations"], "solve_time_s": a["solve_time_s"], "q": q})
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=fbp.SEED)
    parser.add_argument("--problems-out", type=Path, help="also write the problem set as JSON lines")
    parser.add_argument("--json-out", type=Path, help="write the per-problem results as JSON")
    parser.add_argument("--skip-mink", action="store_true", help="only the Rust solver (no mink columns)")
    args = parser.parse_args()

    g1 = G1()
    problems = fbp.generate(args.seed, g1.lower, g1.upper, g1.site, g1.body_position)
    if args.problems_out:
        args.problems_out.write_text("".join(json.dumps(fbp.cli_line(p)) + "\n" for p in problems))

    solvers = {"this project": rust_answers(problems)}
    if not args.skip_mink:
        solvers["mink (defaults)"] = [solve_with_mink(g1, p, 1.0) for p in problems]
        solvers["mink (posture gain 0.2)"] = [solve_with_mink(g1, p, 0.2) for p in problems]

    failures = 0
    table = {}
    per_problem = {}
    for name, answers in solvers.items():
        rows = []
        for p, a in zip(problems, answers):
            (target,) = p["targets"]
            p_err, o_err = g1.residuals(a["q"], target)
            within = g1.within(a["q"])
            checked = (p_err <= p["options"]["position_tolerance_m"] + RECHECK_SLACK
                       and o_err <= p["options"]["orientation_tolerance_rad"] + RECHECK_SLACK)
            reachable = p["id"].startswith("reach")
            claimed = a["status"] == "converged"
            false_success = claimed and not (checked and reachable)
            if not within:
                failures += 1
                print(f"JOINT LIMIT VIOLATED by {name} on {p['id']}")
            if false_success:
                failures += 1
                print(f"FALSE SUCCESS by {name} on {p['id']}: {p_err * 1e3:.3f} mm, {o_err:.5f} rad")
            rows.append({"id": p["id"], "start_kind": p["start_kind"], "reachable": reachable,
                         "oriented": "orientation" in target, "status": a["status"],
                         "solved": claimed and checked and within, "position_error_m": p_err,
                         "orientation_error_rad": o_err, "iterations": a["iterations"],
                         "solve_time_s": a["solve_time_s"]})
        per_problem[name] = rows
        reach = [r for r in rows if r["reachable"]]
        far = [r for r in rows if not r["reachable"]]
        table[name] = {
            "reachable solved": f"{sum(r['solved'] for r in reach)}/{len(reach)}",
            "with orientation": f"{sum(r['solved'] for r in reach if r['oriented'])}/{sum(r['oriented'] for r in reach)}",
            "from mid-range starts": f"{sum(r['solved'] for r in reach if r['start_kind'] == 'middle')}"
                                     f"/{sum(r['start_kind'] == 'middle' for r in reach)}",
            "success on unreachable": f"{sum(r['status'] == 'converged' for r in far)}/{len(far)}",
            "unreachable reported": f"{sum(r['status'] == 'unreachable' for r in far)}/{len(far)}",
            "position error p90, reachable (mm)": f"{np.percentile([r['position_error_m'] for r in reach], 90) * 1e3:.3f}",
            "iterations median": f"{statistics.median(r['iterations'] for r in rows):.0f}",
            "median solve, all (ms)": f"{statistics.median(r['solve_time_s'] for r in rows) * 1e3:.3f}",
            "median solve, reachable (ms)": f"{statistics.median(r['solve_time_s'] for r in reach) * 1e3:.3f}",
        }

    print(f"G1 fixed-base reach set, seed {args.seed}: {len(problems)} problems "
          f"({', '.join(f'{k} {v}' for k, v in fbp.COUNTS.items())}); mink {getattr(mink, '__version__', '')} with daqp")
    names = list(solvers)
    width = max(len(k) for k in next(iter(table.values())))
    print(f"| {'':<{width}} | " + " | ".join(names) + " |")
    print(f"|{'-' * (width + 2)}|" + "|".join("-" * (len(n) + 2) for n in names) + "|")
    for key in table[names[0]]:
        print(f"| {key:<{width}} | " + " | ".join(f"{table[n][key]:>{len(n)}}" for n in names) + " |")
    rust_median = statistics.median(r["solve_time_s"] for r in per_problem["this project"])
    for name in names[1:]:
        other = statistics.median(r["solve_time_s"] for r in per_problem[name])
        print(f"median solve time ratio {name} / this project = {other / rust_median:.1f}x")
    print("solved: the solver says converged and MuJoCo's FK of its answer is within 1e-3 m / 1e-3 rad and the limits")
    if args.json_out:
        args.json_out.write_text(json.dumps({"seed": args.seed, "table": table, "problems": per_problem}, indent=1))
    print(f"joint-limit violations and false successes: {failures}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
