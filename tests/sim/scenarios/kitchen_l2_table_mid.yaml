name: kitchen_l2_table_mid
room: kitchen
layout: layout_2
target: table_mid
seed: 2894531861
start_pose:
  x: 2.3364
  y: 1.2001
  yaw_deg: -101.5
time_budget_s: 90.0
success_radius_m: 0.1
