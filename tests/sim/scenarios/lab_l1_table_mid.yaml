name: lab_l1_table_mid
room: lab
layout: layout_1
target: table_mid
seed: 3904184389
start_pose:
  x: -2.3387
  y: -3.2265
  yaw_deg: 33.12
time_budget_s: 90.0
success_radius_m: 0.1
