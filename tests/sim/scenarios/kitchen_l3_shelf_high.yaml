name: kitchen_l3_shelf_high
room: kitchen
layout: layout_3
target: shelf_high
seed: 3110231050
start_pose:
  x: 0.192
  y: 0.5335
  yaw_deg: -128.33
time_budget_s: 90.0
success_radius_m: 0.1
