# The HEAD graph on the simulator with `navigation` replaced by a Python node: plug-in replacement.
#
#   headctl launch launch_configs/sim_plugin_navigation.yaml scenario:=lab_l1_table_mid
#
# Identical to sim.yaml (same nodes, arguments and parameters; tests/e2e/test_launch_configs.py checks it)
# except for the `navigation` node: tests/e2e/plugin_navigation.py, a goal-bearing walker over the test
# harness's Cyclone DDS client that subscribes and publishes exactly the topics of the Rust node
# (point_tracker/track, localization/head_pose, nav_camera/camera_info -> navigation/targets, navigation/plan).
# It keeps the node name `navigation`, so the rest of the graph cannot tell the difference.
# headctl has no include action, hence the copy; edit both files together.
launch:
- arg: {name: scenario, default: kitchen_l2_table_mid, description: "trial (tests/sim/scenarios/<name>.yaml) or a path"}
- arg: {name: mode, default: kinematic, description: "simulator mode: kinematic (joints and pelvis set directly) or physics"}
- arg: {name: controller_backend, default: ik, description: "whole_body_controller backend: ik (kinematic mode), locomotion or onnx (physics mode)"}
- arg: {name: reach_body, default: whole_body, description: "what reaching may plan for the body: whole_body (ik, onnx backends) or standing (locomotion: the stance kept, the base steps towards the goal)"}
- arg: {name: model_path, default: "$(dirname)/../.cache/g1_policy/ppo_g1_29dof.onnx", description: "locomotion backend: the walking policy (fetched by scripts/setup); onnx backend: the three-point policy"}
- arg: {name: gantry_release_s, default: "3.0", description: "simulator, physics: each trial starts in the gantry, released after the legs have been stiff this long"}
- arg: {name: normalizer_path, default: "", description: "onnx backend: the policy's state normaliser"}
- arg: {name: tracker_backend, default: lk, description: "point_tracker backend: lk or onnx"}
- arg: {name: use_sim_time, default: "true", description: "every node follows the simulator's /clock"}
- arg: {name: max_real_time_factor, default: "1.0", description: "simulator: 1 never runs ahead of the wall clock, 0 as fast as it can"}
- arg: {name: lockstep, default: "true", description: "simulated time advances only when the project's nodes have answered their last tick (tests/sim/README.md, Lockstep); the plug-in does not take part"}
# Lockstep: no loop ticks at the same simulated instant as a loop it takes messages from (it would race the
# message), so the consumers' ticks are shifted by lockstep_offset_s along the data flow: navigation 0,
# reaching 2 ms, arbiter 4 ms, whole_body_controller 6 ms (one simulator step each).
- arg: {name: lockstep_nodes, default: "g1_bridge,whole_body_controller,point_tracker,reaching,arbiter", description: "lockstep: the nodes whose first answer the simulation start waits for"}
- arg: {name: nav_camera_rate_hz, default: "10.0", description: "simulator: navigation camera rate (rendering costs ~15 ms of CPU a frame)"}
- arg: {name: reach_camera_rate_hz, default: "10.0", description: "simulator: reach RGB-D camera rate"}
- arg: {name: crouch, default: "false", description: "as in sim.yaml: a goal out of reach standing is reached crouching (physics, locomotion, reach_body standing)"}
- arg: {name: params_file, default: "$(dirname)/params/sim.yaml", description: "parameters of the project's nodes"}
- arg: {name: operator_view, default: "false", description: "also start the relay for rviz2/Foxglove (launch_configs/views/README.md)"}

- node:
    pkg: headsim
    exec: $(dirname)/../.venv/bin/python
    args: $(dirname)/../tests/sim/headsim/__main__.py
    name: headsim
    param:
    - {name: mode, value: $(var mode)}
    - {name: scenario, value: $(var scenario)}
    - {name: max_real_time_factor, value: $(var max_real_time_factor)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: lockstep_nodes, value: "$(var lockstep_nodes)"}
    - {name: gantry_release_s, value: $(var gantry_release_s)}
    - {name: nav_camera_rate_hz, value: $(var nav_camera_rate_hz)}
    - {name: reach_camera_rate_hz, value: $(var reach_camera_rate_hz)}
    output: screen

- node:
    pkg: g1_bridge
    exec: g1_bridge
    name: g1_bridge
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    output: screen

- node:
    pkg: whole_body_controller
    exec: whole_body_controller
    name: whole_body_controller
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: lockstep_offset_s, value: 0.006}
    - {name: crouch.enabled, value: $(var crouch)}
    - {name: backend, value: $(var controller_backend)}
    - {name: model_path, value: $(var model_path)}
    - {name: normalizer_path, value: $(var normalizer_path)}
    output: screen

- node:
    pkg: point_tracker
    exec: point_tracker
    name: point_tracker
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: backend, value: $(var tracker_backend)}
    respawn: true
    respawn_delay: 0.5
    output: screen

- node:
    pkg: reaching
    exec: reaching
    name: reaching
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: lockstep_offset_s, value: 0.002}
    - {name: body, value: $(var reach_body)}
    - {name: stand.crouch, value: $(var crouch)}
    output: screen

- node:
    pkg: head_tests
    exec: $(dirname)/../.venv/bin/python
    args: $(dirname)/../tests/e2e/plugin_navigation.py
    name: navigation
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    output: screen

- node:
    pkg: arbiter
    exec: arbiter
    name: arbiter
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: lockstep_offset_s, value: 0.004}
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
