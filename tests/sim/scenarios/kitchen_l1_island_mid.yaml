name: kitchen_l1_island_mid
room: kitchen
layout: layout_1
target: island_mid
seed: 4072306536
start_pose:
  x: 1.6782
  y: 1.1945
  yaw_deg: -117.12
time_budget_s: 90.0
success_radius_m: 0.1
