name: lab_l2_chair_seat
room: lab
layout: layout_2
target: chair_seat
seed: 2612302663
start_pose:
  x: 4.2904
  y: 3.1858
  yaw_deg: -108.63
time_budget_s: 90.0
success_radius_m: 0.1
