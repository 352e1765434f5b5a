name: kitchen_l2_counter_front
room: kitchen
layout: layout_2
target: counter_front
seed: 4276890930
start_pose:
  x: -1.5437
  y: -0.4171
  yaw_deg: -41.55
time_budget_s: 90.0
success_radius_m: 0.1
