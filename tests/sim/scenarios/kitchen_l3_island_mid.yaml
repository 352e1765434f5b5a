name: kitchen_l3_island_mid
room: kitchen
layout: layout_3
target: island_mid
seed: 511830519
start_pose:
  x: 0.7962
  y: 0.982
  yaw_deg: -136.54
time_budget_s: 90.0
success_radius_m: 0.1
