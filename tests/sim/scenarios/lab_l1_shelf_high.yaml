name: lab_l1_shelf_high
room: lab
layout: layout_1
target: shelf_high
seed: 1239970748
start_pose:
  x: 0.2876
  y: 1.1682
  yaw_deg: 7.37
time_budget_s: 90.0
success_radius_m: 0.1
