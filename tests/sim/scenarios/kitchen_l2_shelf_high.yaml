name: kitchen_l2_shelf_high
room: kitchen
layout: layout_2
target: shelf_high
seed: 583471205
start_pose:
  x: 0.0578
  y: 0.9455
  yaw_deg: -151.57
time_budget_s: 90.0
success_radius_m: 0.1
