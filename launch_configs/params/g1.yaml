# Parameters of the HEAD graph on the real Unitree G1 (launch_configs/g1.yaml). One section per node name.
# Most values are the nodes' own defaults, written out so that a reader sees what runs on the robot;
# change them here, not in the launch file. Values the launch file passes as `-p` (the network interface,
# the policy files, devices) win over this file.

g1_bridge:
  ros__parameters:
    # The robot's DDS domain. Its network interface comes from the launch argument network_interface.
    robot_domain_id: 0
    # Safety chain (nodes/g1_bridge/README.md): the robot defaults. Do not widen the watchdogs on hardware.
    command_timeout_s: 0.1
    lowstate_timeout_s: 0.1
    arm_command_max_age_s: 0.5
    ramp_s: 2.0
    damping_kd: 8.0
    kp_max: 200.0
    kd_max: 15.0
    # Fraction of the URDF joint speed limits the bridge clamps to; lower it (down to 0.05) for a first,
    # cautious run, knowing the policy then tracks its targets more slowly.
    velocity_limit_scale: 1.0
    damping_on_remote_select: true

whole_body_controller:
  ros__parameters:
    # rate_hz: 0 (the default) is the backend's own: 50 Hz for locomotion (its training rate), 30 Hz for onnx (fact sheet §2)
    target_history: 5
    target_stride: 4
    use_angular_velocity: false
    inference_threads: 1
    target_timeout_s: 0.5
    state_timeout_s: 0.25

point_tracker:
  ros__parameters:
    history_length: 60       # 2 s of the 30 Hz webcam a query may refer to
    image_queue_depth: 2

reaching:
  ros__parameters:
    hand: auto
    body: standing           # the locomotion controller walks; it does not crouch or lean
    approach_s: 2.0
    rate_hz: 30.0
    state_timeout_s: 0.5
    depth_timeout_s: 0.5
    depth_min_m: 0.2         # a D435 returns no depth closer than ~0.2 m at 640x480
    depth_max_m: 3.0

navigation:
  ros__parameters:
    rate_hz: 30.0
    max_speed_m_s: 0.3
    stop_distance_m: 0.45
    use_depth: true

arbiter:
  ros__parameters:
    reach_distance_m: 0.6
    success_radius_m: 0.10
    lost_timeout_s: 2.0
    success_check: measured

# The reach camera: Intel's ROS 2 driver realsense2_camera (realsense-ros 4.x), run as node `reach_camera`.
# Topics come out as /reach_camera/color/image_raw, /reach_camera/color/camera_info and
# /reach_camera/aligned_depth_to_color/image_raw (16UC1, mm; g1.yaml remaps it to reach_camera/depth/image_raw).
reach_camera:
  ros__parameters:
    camera_name: reach_camera            # frame ids reach_camera_color_optical_frame, as in urdf/
    align_depth:
      enable: true                       # depth registered to the colour image, which reaching needs
    enable_color: true
    enable_depth: true
    enable_infra1: false
    enable_infra2: false
    enable_gyro: false
    enable_accel: false
    # realsense-ros >= 4.54 names; 4.51 used rgb_camera.profile and depth_module.profile.
    rgb_camera:
      color_profile: 640x480x30
    depth_module:
      depth_profile: 640x480x30
    # The bridge publishes the robot's tf from urdf/ (d435 mount included): the driver must not add its own.
    publish_tf: false
