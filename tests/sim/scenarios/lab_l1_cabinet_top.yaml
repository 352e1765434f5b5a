name: lab_l1_cabinet_top
room: lab
layout: layout_1
target: cabinet_top
seed: 2307144053
start_pose:
  x: -2.6167
  y: 2.5741
  yaw_deg: -116.81
time_budget_s: 90.0
success_radius_m: 0.1
