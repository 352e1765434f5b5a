# Parameters of the HEAD graph on the simulator (launch_configs/sim.yaml, sim_plugin_navigation.yaml).
# ROS 2 parameter YAML: one section per node name. There is deliberately no `/**` section: the simulator
# (tests/sim/headsim) rejects parameters it does not know, and `use_sim_time` is given to each node by the
# launch file instead (its `use_sim_time` argument).
# Values the launch files pass as `-p` (backends, scenario, mode) win over this file.

g1_bridge:
  ros__parameters:
    # The bridge's watchdogs run on the wall clock (right for the robot). The simulator on this 2-core
    # machine runs at 0.5-1x real time and pauses up to ~0.1 s while it renders, so the robot defaults
    # (0.1 s) would damp the simulated robot for nothing; 1 s still catches a dead controller or simulator.
    command_timeout_s: 1.0
    lowstate_timeout_s: 1.0
    arm_command_max_age_s: 2.0
    ramp_s: 2.0
    # The simulator shares the ROS graph's DDS participant (rt/lowcmd, rt/lowstate on the same domain).
    robot_domain_id: -1

whole_body_controller:
  ros__parameters:
    # rate_hz is left at 0, the backend's own rate: 30 Hz for ik and onnx, 50 Hz for locomotion (the walking
    # policy's training rate; it refuses any other).
    # The ik backend refuses to start unless the kinematic simulator subscribes sim/base_pose_command
    # within this time (wall clock); loading the MuJoCo scene takes 5-20 s on a loaded 2-core machine.
    sim_check_timeout_s: 60.0
    target_timeout_s: 0.5
    state_timeout_s: 0.5
    # locomotion: walking, the arms are held in a carry pose (forearms up, hands at 1.0 m, 0.19 m ahead of
    # the waist, elbows at 0.9 m) instead of the policy's swing, which puts the wrists 0.27 m ahead at
    # 0.65 m: into a table's edge as the robot walks up to it.
    carry_arm_q: [0.5, 0.25, 0.0, -1.0, 0.0, 0.0, 0.0]
    # A standing robot walks again when its target moved this far: reaching's step to the furniture (body
    # standing) is often 0.1-0.15 m, and the default 0.15 m left it unwalked and the hand short.
    walk.start_distance_m: 0.1
    # The waist stays the walking policy's (it does not lean the torso to the head target). Leaning it by
    # IK with the gravity torque fed forward, the torso fell back to the waist's limit while the arm rose to
    # a high shelf, against a forward command (a bag of lab_l2_shelf_high), and the G1 fell: 3 of the 24
    # physics trials. Off: no fall in the 24 (see docs/locomotion.md).
    waist_follows_head: false
    # The arm joints the IK moves turn at most this fast: at the motors' speed the shoulder was commanded at
    # 3 rad/s and the reaction pushed the torso back faster than the policy recovers.
    arm_max_joint_speed_rad_s: 1.0

point_tracker:
  ros__parameters:
    history_length: 30      # at the simulator's 10 Hz: 3 s of images a query may refer to
    image_queue_depth: 2

reaching:
  ros__parameters:
    hand: auto
    approach_s: 2.0
    # Over a counter top 0.3 m ahead of the eye (kitchen_l1_island_mid: the goal 0.4 m beyond the
    # face) the controller's arm, hand 0.15 m above the goal, hung its elbow 0.02 m over the top's
    # edge and touched it; 0.25 m lifts the upper arm clear.
    approach_clearance_m: 0.25
    # Touching, not grasping: a pose whose palm ends within 5 cm of the goal point is taken (the
    # benchmark counts 10 cm from the target's surface); the default 1 cm turns away goals at the
    # edge of the arm's reach (a high shelf).
    reach_tolerance_m: 0.05
    rate_hz: 30.0
    state_timeout_s: 0.5
    depth_timeout_s: 1.0
    # body standing (the locomotion controller): at 0.2 m the hips touched a counter's and a cabinet's body
    # (kitchen_l1_counter_back, lab_l1_cabinet_top); the stop band lets the robot end 0.08 m past its target.
    stand.body_clearance_m: 0.3
    # A lean this far reaches table goals the upright arm misses by 0.06-0.09 m, with a controller whose
    # waist follows the head target. The locomotion controller's no longer does (waist_follows_head: false
    # above), so the planned lean is not made; the 24-trial figures of 2026-12-22 were measured with this
    # value, and 0 (plan no lean) is not measured yet.
    stand.max_waist_pitch_rad: 0.25

navigation:
  ros__parameters:
    rate_hz: 30.0
    horizon: 10
    step_s: 0.3
    max_speed_m_s: 0.3
    stop_distance_m: 0.45   # inside the arbiter's reach_distance_m, so the hand-over to reaching can happen
    use_depth: true         # the reach camera's depth: obstacles and the goal's distance
    # A track lost for good (the lk point slid off the ball, lab_l1_table_mid) leaves the walk round a
    # table to the goal's far side on the goal's last 3D point: 15 s and more. As long as the arbiter's
    # placed_goal_memory_s.
    goal_memory_s: 20.0

arbiter:
  ros__parameters:
    reach_distance_m: 0.6   # goal this close (horizontally, from the head) and seen by the reach camera: reach
    # The benchmark counts 0.10 m from the target's surface (tests/sim/scenarios); the arbiter measures
    # to the point it placed (on the surface it saw), and the hand stops where it is at success, aimed
    # reaching's touch_offset_z_m (0.05 m) above that point. 0.09 m leaves the hand room to arrive and
    # keeps the few centimetres between the two measures from turning a touch into a miss.
    success_radius_m: 0.09
    lost_timeout_s: 5.0     # the lk tracker drops a small target for up to ~2.5 s while walking at it (then re-detects)
    placed_goal_memory_s: 20.0  # a goal placed in 3D survives a lost track this long: navigation's goal_memory_s
    success_check: measured # the hand by FK of joint_states + head pose, not the commanded target
