# The whole HEAD graph on the MuJoCo simulator (tests/sim/headsim), one process per node.
#
#   headctl launch launch_configs/sim.yaml                                  # kitchen trial, kinematic mode
#   headctl launch launch_configs/sim.yaml scenario:=lab_l2_chair_seat navigation_backend:=geometric
#   headctl launch launch_configs/sim.yaml mode:=physics controller_backend:=locomotion reach_body:=standing   # MuJoCo physics: the G1
#                                                                           # walks on the fetched walking policy
#   headctl launch launch_configs/sim.yaml --print                          # each node's command line
#
# What runs (DESIGN.md's node table):
#   headsim                the simulator: rt/lowstate, both cameras, /clock, localization/head_pose (its
#                          ground truth stands in for the mocap), sim/ground_truth/*; takes rt/lowcmd and,
#                          in kinematic mode, sim/base_pose_command
#   g1_bridge              joint_command -> rt/lowcmd with the safety chain; starts PASSIVE: nothing moves
#                          until something calls the service g1_bridge/arm (std_srvs/SetBool true), e.g.
#                          the delivery runner, or by hand once the controller runs
#   whole_body_controller  wbc/targets -> joint_command (backend ik: kinematic tracker that also drives the
#                          simulated pelvis; backend locomotion: the walking policy for the legs and QP IK for
#                          the arms, needs mode:=physics; backend onnx: a three-point policy of your own)
#   point_tracker          follows the operator's pixel over nav_camera/image_raw
#   reaching               the reach camera's RGB-D goal -> whole-body reach targets
#   navigation             the tracked goal -> navigation/plan and navigation/targets
#   arbiter                the `deliver` action: chooses which targets go to wbc/targets
#
# Every node runs on the simulator's clock (use_sim_time, /clock). The simulator is started with the
# project's virtual environment (.venv, made by scripts/setup) by path, relative to this file.
# A node that fails ends the whole launch (headctl's policy); point_tracker respawns (fault tests kill it).
launch:
- arg: {name: scenario, default: kitchen_l2_table_mid, description: "trial (tests/sim/scenarios/<name>.yaml) or a path"}
- arg: {name: mode, default: kinematic, description: "simulator mode: kinematic (joints and pelvis set directly) or physics"}
- arg: {name: controller_backend, default: ik, description: "whole_body_controller backend: ik (kinematic mode), locomotion or onnx (physics mode)"}
- arg: {name: reach_body, default: whole_body, description: "what reaching may plan for the body: whole_body (ik, onnx backends) or standing (locomotion: the stance kept, the base steps towards the goal)"}
- arg: {name: model_path, default: "$(dirname)/../.cache/g1_policy/ppo_g1_29dof.onnx", description: "locomotion backend: the walking policy (fetched by scripts/setup); onnx backend: the three-point policy"}
- arg: {name: gantry_release_s, default: "3.0", description: "simulator, physics: each trial starts in the gantry, released after the legs have been stiff this long"}
- arg: {name: normalizer_path, default: "", description: "onnx backend: the policy's state normaliser"}
- arg: {name: navigation_backend, default: geometric, description: "navigation planner: geometric, onnx (needs navigation_model_path) or auto"}
- arg: {name: navigation_model_path, default: "", description: "onnx navigation: the model (contract in nodes/navigation/README.md)"}
- arg: {name: tracker_backend, default: lk, description: "point_tracker backend: lk or onnx"}
- arg: {name: use_sim_time, default: "true", description: "every node follows the simulator's /clock"}
- arg: {name: max_real_time_factor, default: "1.0", description: "simulator: 1 never runs ahead of the wall clock, 0 as fast as it can"}
- arg: {name: lockstep, default: "true", description: "simulated time advances only when every node below has answered its last tick (tests/sim/README.md, Lockstep); false: free-running"}
# Lockstep: no loop ticks at the same simulated instant as a loop it takes messages from (it would race the
# message), so the consumers' ticks are shifted by lockstep_offset_s along the data flow: navigation 0,
# reaching 2 ms, arbiter 4 ms, whole_body_controller 6 ms (one simulator step each).
- arg: {name: lockstep_nodes, default: "g1_bridge,whole_body_controller,point_tracker,reaching,navigation,arbiter", description: "lockstep: the nodes whose first answer the simulation start waits for"}
- arg: {name: nav_camera_rate_hz, default: "10.0", description: "simulator: navigation camera rate (rendering costs ~15 ms of CPU a frame)"}
- arg: {name: reach_camera_rate_hz, default: "10.0", description: "simulator: reach RGB-D camera rate"}
- arg: {name: crouch, default: "false", description: "physics with the locomotion controller and reach_body standing: a goal out of reach standing is reached crouching on the feet (whole_body_controller crouch.enabled, reaching stand.crouch); off by default, it still falls in deep crouches (README, The 24 trials in physics)"}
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
    pkg: navigation
    exec: navigation
    name: navigation
    param:
    - {from: $(var params_file)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: lockstep, value: $(var lockstep)}
    - {name: backend, value: $(var navigation_backend)}
    - {name: model_path, value: $(var navigation_model_path)}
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
