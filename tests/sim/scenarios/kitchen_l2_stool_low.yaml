name: kitchen_l2_stool_low
room: kitchen
layout: layout_2
target: stool_low
seed: 3318260451
start_pose:
  x: 1.2651
  y: -0.6698
  yaw_deg: 45.34
time_budget_s: 90.0
success_radius_m: 0.1
