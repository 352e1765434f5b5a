name: lab_l2_stool_low
room: lab
layout: layout_2
target: stool_low
seed: 404285874
start_pose:
  x: -4.1721
  y: -3.1473
  yaw_deg: 43.9
time_budget_s: 90.0
success_radius_m: 0.1
