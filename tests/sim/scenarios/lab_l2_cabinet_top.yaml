name: lab_l2_cabinet_top
room: lab
layout: layout_2
target: cabinet_top
seed: 877548987
start_pose:
  x: 3.7072
  y: 1.6652
  yaw_deg: -70.73
time_budget_s: 90.0
success_radius_m: 0.1
