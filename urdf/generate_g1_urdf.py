#!/usr/bin/env python3
"""Generate urdf/g1_29dof.urdf from Unitree's G1 29-DoF rev 1.0 description.

Kinematics (joint origins, axes, limits) and inertials are taken unchanged from Unitree's
g1_29dof_rev_1_0.urdf (unitree_ros, BSD-3-Clause). Mesh collisions are replaced by simple
shapes (boxes, cylinders, spheres) so that no mesh files are needed, visuals are the same
simple shapes, and the frames HEAD needs (tracking sites, cameras) are added as fixed joints.
See urdf/README.md for every frame.

Usage: python3 urdf/generate_g1_urdf.py REFERENCE.urdf > urdf/g1_29dof.urdf
"""
import math
import sys
import xml.etree.ElementTree as ET

HALF_PI = math.pi / 2.0

# Simple collision shapes per link: (kind, dims, xyz, rpy). Cylinders are along their local z,
# rotated with rpy. Limb shapes are sized from the joint offsets of the reference; the thigh and
# hand shapes use the IK capsule radii of the deployment's g1_mink.xml (0.07 m thigh, 0.05 m hand).
SHAPES = {
    "pelvis_contour_link": [("box", (0.12, 0.20, 0.10), (0.0, 0.0, -0.03), (0, 0, 0))],
    "torso_link": [("box", (0.13, 0.18, 0.24), (0.0, 0.0, 0.14), (0, 0, 0))],
    "head_link": [("sphere", (0.07,), (0.01, 0.0, 0.44), (0, 0, 0))],
}
for side, s in (("left", 1.0), ("right", -1.0)):
    SHAPES.update({
        f"{side}_hip_pitch_link": [("cylinder", (0.045, 0.06), (0.0, s * 0.045, -0.025), (HALF_PI, 0, 0))],
        f"{side}_hip_roll_link": [("cylinder", (0.07, 0.20), (0.02, 0.0, -0.10), (0, 0, 0))],
        f"{side}_hip_yaw_link": [("cylinder", (0.05, 0.15), (-0.04, 0.0, -0.09), (0, 0, 0))],
        f"{side}_knee_link": [("cylinder", (0.045, 0.26), (0.0, 0.0, -0.15), (0, 0, 0))],
        f"{side}_ankle_pitch_link": [("sphere", (0.02,), (0.0, 0.0, 0.0), (0, 0, 0))],
        # Foot sole box spanning Unitree's four contact spheres (kept below as well).
        f"{side}_ankle_roll_link": [("box", (0.18, 0.07, 0.03), (0.035, 0.0, -0.015), (0, 0, 0))],
        f"{side}_shoulder_yaw_link": [("cylinder", (0.03, 0.10), (0.008, 0.0, -0.05), (0, 0, 0))],
        f"{side}_elbow_link": [("cylinder", (0.028, 0.10), (0.05, 0.0, -0.005), (0, HALF_PI, 0))],
        f"{side}_wrist_roll_link": [("cylinder", (0.025, 0.038), (0.019, 0.0, 0.0), (0, HALF_PI, 0))],
        f"{side}_wrist_pitch_link": [("sphere", (0.025,), (0.023, 0.0, 0.0), (0, 0, 0))],
        f"{side}_wrist_yaw_link": [("cylinder", (0.05, 0.13), (0.115, 0.0, 0.0), (0, HALF_PI, 0))],
    })

# Optical frames (REP-103): z forward, x right, y down, relative to an x-forward body frame.
OPTICAL_RPY = (-HALF_PI, 0.0, -HALF_PI)
# Extra frames: (child, parent, xyz, rpy). Figures: head-deploy-facts.md §1.4 and §4.3.
FRAMES = [
    ("head_track", "torso_link", (0.0039635, 0.0, 0.4), (0, 0, 0)),
    ("left_hand_track", "left_wrist_yaw_link", (0.1192, 0.0046, 0.0), (0, 0, 0)),
    ("right_hand_track", "right_wrist_yaw_link", (0.1192, -0.0046, 0.0), (0, 0, 0)),
    # Navigation camera: chosen mount 6 cm in front of head_track, level, looking forward.
    ("nav_camera_link", "head_link", (0.06, 0.0, 0.444), (0, 0, 0)),
    ("nav_camera_optical_frame", "nav_camera_link", (0, 0, 0), OPTICAL_RPY),
    # Reach camera: the D435 mount (same as d435_link) ...
    ("reach_camera_link", "torso_link", (0.0576235, 0.01753, 0.42987), (0, 0.8307767239493009, 0)),
    # ... with the deployment's extra +2 degree pitch of the colour image (reaching_server.py).
    ("reach_camera_color_frame", "reach_camera_link", (0, 0, 0), (0, math.pi / 90.0, 0)),
    ("reach_camera_color_optical_frame", "reach_camera_color_frame", (0, 0, 0), OPTICAL_RPY),
]

COLOR = {"dark": "0.2 0.2 0.2 1", "white": "0.7 0.7 0.7 1"}


def fmt(values):
    return " ".join(repr(float(v)) if not isinstance(v, str) else v for v in values)


def geometry(parent, kind, dims):
    g = ET.SubElement(parent, "geometry")
    if kind == "box":
        ET.SubElement(g, "box", size=fmt(dims))
    elif kind == "cylinder":
        ET.SubElement(g, "cylinder", radius=repr(dims[0]), length=repr(dims[1]))
    else:
        ET.SubElement(g, "sphere", radius=repr(dims[0]))


def main(reference_path):
    ref = ET.parse(reference_path).getroot()
    robot = ET.Element("robot", name="g1_29dof")
    # MuJoCo's URDF importer merges fixed links by default; keep them (the tracking frames).
    mj = ET.SubElement(robot, "mujoco")
    ET.SubElement(mj, "compiler", fusestatic="false", discardvisual="false")
    for name, rgba in COLOR.items():
        m = ET.SubElement(robot, "material", name=name)
        ET.SubElement(m, "color", rgba=rgba)

    for link in ref.findall("link"):
        name = link.get("name")
        out = ET.SubElement(robot, "link", name=name)
        inertial = link.find("inertial")
        if inertial is not None:
            out.append(inertial)
        material = "dark" if name in ("pelvis", "head_link", "logo_link") else "white"
        shapes = list(SHAPES.get(name, []))
        # Keep Unitree's own primitive collisions (shoulder cylinders, foot contact spheres).
        for c in link.findall("collision"):
            g = c.find("geometry")[0]
            if g.tag == "mesh":
                continue
            o = c.find("origin")
            xyz = tuple(float(v) for v in o.get("xyz", "0 0 0").split())
            rpy = tuple(float(v) for v in o.get("rpy", "0 0 0").split())
            if g.tag == "cylinder":
                shapes.append(("cylinder", (float(g.get("radius")), float(g.get("length"))), xyz, rpy))
            elif g.tag == "sphere":
                shapes.append(("sphere", (float(g.get("radius")),), xyz, rpy))
            elif g.tag == "box":
                shapes.append(("box", tuple(float(v) for v in g.get("size").split()), xyz, rpy))
        for kind, dims, xyz, rpy in shapes:
            v = ET.SubElement(out, "visual")
            ET.SubElement(v, "origin", xyz=fmt(xyz), rpy=fmt(rpy))
            geometry(v, kind, dims)
            ET.SubElement(v, "material", name=material)
            c = ET.SubElement(out, "collision")
            ET.SubElement(c, "origin", xyz=fmt(xyz), rpy=fmt(rpy))
            geometry(c, kind, dims)

    for joint in ref.findall("joint"):
        robot.append(joint)

    for child, parent, xyz, rpy in FRAMES:
        ET.SubElement(robot, "link", name=child)
        j = ET.SubElement(robot, "joint", name=f"{child}_joint", type="fixed")
        ET.SubElement(j, "origin", xyz=fmt(xyz), rpy=fmt(rpy))
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)

    ET.indent(robot, space="  ")
    header = (
        "<?xml version=\"1.0\"?>\n"
        "<!-- Unitree G1 29-DoF rev 1.0 for HEAD on ROS 2. GENERATED by urdf/generate_g1_urdf.py from\n"
        "     Unitree's g1_29dof_rev_1_0.urdf (unitree_ros, BSD-3-Clause, Copyright Unitree Robotics):\n"
        "     kinematics and inertials unchanged, simple collision/visual shapes, HEAD frames added.\n"
        "     Do not edit by hand; see urdf/README.md. -->\n"
    )
    sys.stdout.write(header + ET.tostring(robot, encoding="unicode") + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: generate_g1_urdf.py REFERENCE.urdf > g1_29dof.urdf")
    main(sys.argv[1])
