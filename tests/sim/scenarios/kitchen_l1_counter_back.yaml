name: kitchen_l1_counter_back
room: kitchen
layout: layout_1
target: counter_back
seed: 115351788
start_pose:
  x: 2.4158
  y: 1.3256
  yaw_deg: 182.71
time_budget_s: 90.0
success_radius_m: 0.1
