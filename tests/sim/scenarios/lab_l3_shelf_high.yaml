name: lab_l3_shelf_high
room: lab
layout: layout_3
target: shelf_high
seed: 2782129443
start_pose:
  x: -0.5531
  y: -1.7859
  yaw_deg: -159.79
time_budget_s: 90.0
success_radius_m: 0.1
