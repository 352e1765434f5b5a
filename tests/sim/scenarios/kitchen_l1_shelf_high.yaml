name: kitchen_l1_shelf_high
room: kitchen
layout: layout_1
target: shelf_high
seed: 1431945877
start_pose:
  x: 1.4613
  y: 0.4627
  yaw_deg: -39.1
time_budget_s: 90.0
success_radius_m: 0.1
