name: lab_l1_stool_low
room: lab
layout: layout_1
target: stool_low
seed: 2180681651
start_pose:
  x: -3.9959
  y: 1.9979
  yaw_deg: 21.54
time_budget_s: 90.0
success_radius_m: 0.1
