name: kitchen_l3_stool_low
room: kitchen
layout: layout_3
target: stool_low
seed: 71728419
start_pose:
  x: -1.7491
  y: -0.5503
  yaw_deg: 107.1
time_budget_s: 90.0
success_radius_m: 0.1
