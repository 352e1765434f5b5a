name: kitchen_l3_counter_side
room: kitchen
layout: layout_3
target: counter_side
seed: 2848014019
start_pose:
  x: 0.7317
  y: 0.5029
  yaw_deg: 18.43
time_budget_s: 90.0
success_radius_m: 0.1
