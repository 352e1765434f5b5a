name: lab_l3_table_mid
room: lab
layout: layout_3
target: table_mid
seed: 2967050628
start_pose:
  x: 1.1566
  y: -0.376
  yaw_deg: 144.79
time_budget_s: 90.0
success_radius_m: 0.1
