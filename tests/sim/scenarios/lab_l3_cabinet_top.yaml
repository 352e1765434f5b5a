name: lab_l3_cabinet_top
room: lab
layout: layout_3
target: cabinet_top
seed: 3923283006
start_pose:
  x: 0.6352
  y: -0.0225
  yaw_deg: 63.55
time_budget_s: 90.0
success_radius_m: 0.1
