name: lab_l2_shelf_high
room: lab
layout: layout_2
target: shelf_high
seed: 1047961932
start_pose:
  x: -4.3751
  y: 1.1788
  yaw_deg: 22.3
time_budget_s: 90.0
success_radius_m: 0.1
