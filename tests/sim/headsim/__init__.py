"""headsim: a MuJoCo Unitree G1 simulator for HEAD on ROS 2 that speaks the robot's DDS protocol.

Modules: `constants` (joint table, frames, cameras: the fact sheet's numbers), `model` (builds a scene
from the fetched G1 model, a room, a furniture layout and the targets), `scenario` (the 24 trial files),
`render` (offscreen RGB / depth / segmentation cameras and their camera_info), `sim` (the physics and
kinematic simulator core, no DDS), `unitree` (LowCmd/LowState packing and CRC), `node` (the DDS node).
"""

import os as _os

# Offscreen CPU rendering by default; MuJoCo picks its GL backend when it is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")
