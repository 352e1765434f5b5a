#!/usr/bin/env python3
"""FK and frame-Jacobian time of the Rust `kinematics` crate against Pinocchio, in the same run.

Run: .venv/bin/python tests/kinematics/bench_fk_vs_pinocchio.py
Rust: `cargo bench -p kinematics --bench fk_jacobian` (1000 seeded configurations, best of 20 passes, every link
pose + CoM; then FK + one 6x35 world-aligned floating-base frame Jacobian). Pinocchio: the same work through
its Python bindings (framesForwardKinematics, i.e. every frame pose but no CoM, so Pinocchio does less; then + computeFrameJacobian LOCAL_WORLD_ALIGNED),
with a free-flyer root. Each Pinocchio call pays the Python binding overhead, so the script also times the same
calls on a one-joint model and reports Pinocchio with that overhead subtracted (an estimate of its C++ time).
"""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))
import kin_common as kc  # noqa: E402

CONFIGURATIONS = 1000
REPEATS = 20


def best_time_per_call(fn, qs):
    best = float("inf")
    for _ in range(REPEATS):
        start = time.perf_counter()
        for q in qs:
            fn(q)
        best = min(best, (time.perf_counter() - start) / len(qs))
    return best


def pinocchio_times(model, frame_name):
    data = model.createData()
    fid = model.getFrameId(frame_name)
    np.random.seed(7)  # pin.randomConfiguration draws from numpy's global generator
    qs = [pin.randomConfiguration(model) if model.nq > 7 else pin.neutral(model) for _ in range(CONFIGURATIONS)]

    def fk(q):
        pin.framesForwardKinematics(model, data, q)

    def fk_jac(q):
        pin.framesForwardKinematics(model, data, q)
        pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)

    return best_time_per_call(fk, qs), best_time_per_call(fk_jac, qs)


def one_joint_model():
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j")
    model.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    model.addBodyFrame("b", j, pin.SE3.Identity(), 0)
    return model


def main():
    out = subprocess.run(["cargo", "bench", "-q", "-p", "kinematics", "--bench", "fk_jacobian", "--", str(kc.G1_URDF)],
                         cwd=kc.REPO, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"cargo bench failed:\n{out.stderr}")
    rust = json.loads([l for l in out.stdout.splitlines() if l.startswith("{")][-1])

    g1 = pin.buildModelFromUrdf(str(kc.G1_URDF), pin.JointModelFreeFlyer())
    pin_fk, pin_jac = pinocchio_times(g1, "left_hand_track")
    tiny = one_joint_model()
    tiny_fk, tiny_jac = pinocchio_times(tiny, "b")
    pin_fk_net, pin_jac_net = max(pin_fk - tiny_fk, 1e-12), max(pin_jac - tiny_jac, 1e-12)

    us = 1e6
    print(f"G1 ({rust['links']} links, floating base), per configuration, best of {REPEATS} x {CONFIGURATIONS}:")
    print(f"{'':32}{'rust (us)':>12}{'pinocchio (us)':>16}{'pin - call overhead':>22}{'ratio rust/pin':>16}{'ratio rust/pin-net':>20}")
    for name, r, p, n in (("FK (rust: links + CoM)", rust["fk_us"], pin_fk * us, pin_fk_net * us),
                          ("FK + 6x35 frame Jacobian", rust["fk_plus_frame_jacobian_us"], pin_jac * us, pin_jac_net * us)):
        print(f"{name:32}{r:>12.3f}{p:>16.3f}{n:>22.3f}{r / p:>16.2f}{r / n:>20.2f}")
    print("ratio < 1: Rust faster. 'pin - call overhead' subtracts the same calls timed on a one-joint model.")


if __name__ == "__main__":
    main()
