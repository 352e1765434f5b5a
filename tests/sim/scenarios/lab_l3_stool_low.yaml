name: lab_l3_stool_low
room: lab
layout: layout_3
target: stool_low
seed: 3650500210
start_pose:
  x: 0.5249
  y: -0.1436
  yaw_deg: 42.4
time_budget_s: 90.0
success_radius_m: 0.1
