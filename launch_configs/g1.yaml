# The HEAD graph on a real Unitree G1: no simulator, the learned whole-body policy, cameras from devices.
#
#   headctl launch launch_configs/g1.yaml network_interface:=enp8s0 \
#       nav_camera_info_url:=file:///home/me/calib/nav_camera.yaml \
#       model_path:=/path/policy.onnx normalizer_path:=/path/normalizer.yaml \
#       head_pose_topic:=/vrpn_mocap/g1_head/pose
#   headctl launch launch_configs/g1.yaml ... --print     # check every command line before touching the robot
#
# Before you start (the G1 can hurt people; nodes/g1_bridge/README.md):
#   1. Hang the robot in its gantry, switch it on, and put it in debug mode with the remote (L2+R2, then
#      L2+A on the stock firmware): low-level control only works in debug mode.
#   2. Connect this PC by Ethernet to the robot's network (192.168.123.0/24) and give that interface's name
#      as network_interface (`ip -br addr` lists them). The bridge talks to the robot on DDS domain 0 of that
#      interface only; the rest of the graph uses your ROS_DOMAIN_ID.
#   3. Calibrate the navigation webcam (ROS camera_calibration, 640x480) and give the file as
#      nav_camera_info_url: navigation turns tracked pixels into rays with its K.
#   4. Start your motion-capture driver (e.g. vrpn_mocap) so that head_pose_topic carries
#      geometry_msgs/PoseStamped of the URDF's `head_link` in the `world` frame (set the rigid body's pivot to
#      head_link in the mocap software, or publish it through a static offset): every node takes the
#      robot's place in the room from it.
#   5. `sudo sysctl -w net.core.rmem_max=4194304` once per boot: raw images need large socket buffers.
#
# What runs: g1_bridge (starts PASSIVE: zero gains; nothing moves until g1_bridge/arm is called with true),
# the two cameras, whole_body_controller (backend locomotion: the fetched walking policy for the legs and
# balance, QP IK for the arms; the crouch for goals too low to reach standing, `crouch.enabled` on the controller
# and `stand.crouch` on reaching, is off: in simulation it still falls in deep crouches; controller_backend:=onnx with model_path and normalizer_path runs a three-point
# policy of your own), point_tracker, reaching, navigation, arbiter. Then arm:
#   0. start the estop heartbeat in a terminal of its own and keep it running:
#      `headctl topic pub /estop std_msgs/msg/Bool '{data: false}' -r 5`. The bridge refuses to arm without it,
#      and damps the robot when it falls silent for estop_heartbeat_timeout_s (the operator's PC or link lost);
#   1. check that joint_command flows (`headctl topic hz /joint_command`),
#   2. call the std_srvs/SetBool service g1_bridge/arm with data: true (e.g. `ros2 service call
#      /g1_bridge/arm std_srvs/srv/SetBool "{data: true}"`): the bridge ramps to the policy's pose over ramp_s;
#   3. `headctl topic pub /estop std_msgs/msg/Bool '{data: true}' --once` damps every motor at once
#      (so does the remote's select button, or stopping this launch with Ctrl-C).
# A node that fails ends the whole launch and the bridge damps the robot as it stops.
launch:
- arg: {name: network_interface, description: "the Ethernet interface the G1 is on, e.g. enp8s0 (required)"}
- arg: {name: controller_backend, default: locomotion, description: "whole_body_controller backend: locomotion (walking policy + arm IK) or onnx (a three-point policy)"}
- arg: {name: model_path, default: "$(dirname)/../.cache/g1_policy/ppo_g1_29dof.onnx", description: "the policy, ONNX (contracts: nodes/wbc/README.md); default the walking policy scripts/setup fetches"}
- arg: {name: normalizer_path, default: "", description: "onnx backend: the policy's state normaliser {mean, var}, YAML or JSON"}
- arg: {name: nav_camera_info_url, description: "calibration of the navigation webcam, file:///... ROS camera_calibration YAML (required)"}
- arg: {name: head_pose_topic, default: localization/head_pose, description: "PoseStamped of head_link in world from the mocap; every consumer is remapped to it"}
- arg: {name: nav_camera_device, default: /dev/video0, description: "the 90-degree USB webcam on the head (a /dev/v4l/by-id/... path survives replugging)"}
- arg: {name: nav_camera_pixel_format, default: MJPG, description: "V4L2 FOURCC; MJPG gives 640x480 at 30 Hz over USB 2"}
- arg: {name: start_reach_camera, default: "true", description: "start Intel's realsense2_camera driver for the D435 here (false: you run it yourself)"}
- arg: {name: realsense_exec, default: /opt/ros/jazzy/lib/realsense2_camera/realsense2_camera_node, description: "the realsense2_camera node executable of your ROS 2 install"}
- arg: {name: navigation_backend, default: geometric, description: "navigation planner: geometric, onnx (needs navigation_model_path) or auto"}
- arg: {name: navigation_model_path, default: "", description: "onnx navigation: the model (contract in nodes/navigation/README.md)"}
- arg: {name: tracker_backend, default: lk, description: "point_tracker backend: lk or onnx"}
- arg: {name: params_file, default: "$(dirname)/params/g1.yaml", description: "parameters of the nodes"}
- arg: {name: estop_heartbeat_timeout_s, default: "1.0", description: "g1_bridge: no estop message this long while ACTIVE damps the robot (0: off, the estop latched)"}
- arg: {name: operator_view, default: "false", description: "also start the relay for rviz2/Foxglove (launch_configs/views/README.md)"}

# The robot link. rt/lowcmd and rt/lowstate on the robot's domain 0, on network_interface only.
- node:
    pkg: g1_bridge
    exec: g1_bridge
    name: g1_bridge
    param:
    - {from: $(var params_file)}
    - {name: network_interface, value: $(var network_interface)}
    - {name: estop_heartbeat_timeout_s, value: $(var estop_heartbeat_timeout_s)}
    remap:
    - {from: localization/head_pose, to: $(var head_pose_topic)}
    output: screen

# Navigation camera: nav_camera/image_raw + nav_camera/camera_info, frame nav_camera_optical_frame.
- node:
    pkg: camera
    exec: camera
    name: nav_camera
    param:
    - {name: camera_name, value: nav_camera}
    - {name: source, value: v4l2}
    - {name: device, value: $(var nav_camera_device)}
    - {name: pixel_format, value: $(var nav_camera_pixel_format)}
    - {name: width, value: 640}
    - {name: height, value: 480}
    - {name: fps, value: 30.0}
    - {name: camera_info_url, value: $(var nav_camera_info_url)}
    output: screen

# Reach camera: the G1's built-in D435. The project's `camera` node reads V4L2 colour only (no RealSense
# depth), so the depth comes from Intel's driver; its aligned depth is renamed to the topic reaching reads.
- node:
    pkg: realsense2_camera
    exec: $(var realsense_exec)
    name: reach_camera
    if: $(var start_reach_camera)
    param:
    - {from: $(var params_file)}
    remap:
    - {from: /reach_camera/aligned_depth_to_color/image_raw, to: /reach_camera/depth/image_raw}
    output: screen

# The learned three-point tracking policy (never the ik backend: it refuses real hardware).
- node:
    pkg: whole_body_controller
    exec: whole_body_controller
    name: whole_body_controller
    param:
    - {from: $(var params_file)}
    - {name: backend, value: $(var controller_backend)}
    - {name: model_path, value: $(var model_path)}
    - {name: normalizer_path, value: $(var normalizer_path)}
    remap:
    - {from: localization/head_pose, to: $(var head_pose_topic)}
    output: screen

- node:
    pkg: point_tracker
    exec: point_tracker
    name: point_tracker
    param:
    - {from: $(var params_file)}
    - {name: backend, value: $(var tracker_backend)}
    respawn: true
    respawn_delay: 0.5
    output: screen

# reaching reads K from the colour stream's camera_info (the D435 driver has no reach_camera/camera_info).
- node:
    pkg: reaching
    exec: reaching
    name: reaching
    param:
    - {from: $(var params_file)}
    remap:
    - {from: localization/head_pose, to: $(var head_pose_topic)}
    - {from: reach_camera/camera_info, to: reach_camera/color/camera_info}
    output: screen

- node:
    pkg: navigation
    exec: navigation
    name: navigation
    param:
    - {from: $(var params_file)}
    - {name: backend, value: $(var navigation_backend)}
    - {name: model_path, value: $(var navigation_model_path)}
    remap:
    - {from: localization/head_pose, to: $(var head_pose_topic)}
    - {from: reach_camera/camera_info, to: reach_camera/color/camera_info}
    output: screen

# The arbiter also reads the head pose (success check by FK) and the reach camera's K.
- node:
    pkg: arbiter
    exec: arbiter
    name: arbiter
    param:
    - {from: $(var params_file)}
    remap:
    - {from: localization/head_pose, to: $(var head_pose_topic)}
    - {from: reach_camera/camera_info, to: reach_camera/color/camera_info}
    output: screen

# Optional: wbc/targets as tf frames and a PoseArray, the navigation image with the tracked goal drawn on it
# (operator_view/nav_image), for the viewer layouts of launch_configs/views/.
- node:
    pkg: head_tests
    exec: $(dirname)/../.venv/bin/python
    args: $(dirname)/../tests/e2e/operator_view/relay.py
    name: operator_view
    if: $(var operator_view)
    output: screen
