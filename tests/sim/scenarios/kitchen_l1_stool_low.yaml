name: kitchen_l1_stool_low
room: kitchen
layout: layout_1
target: stool_low
seed: 1546306786
start_pose:
  x: -1.6304
  y: -0.8053
  yaw_deg: -17.91
time_budget_s: 90.0
success_radius_m: 0.1
