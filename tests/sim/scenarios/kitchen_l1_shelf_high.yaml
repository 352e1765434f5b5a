name: kitchen_l1_shelf_high
room: kitchen
layout: layout_1
target: shelf_high
seed: 1431945877
start_pose:
  x: 1.1699
  y: -1.4972
  yaw_deg: 30.0
time_budget_s: 90.0
success_radius_m: 0.1
