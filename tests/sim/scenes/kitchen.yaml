# The narrow kitchen: 6 m × 4.4 m (walls at x = ±3, y = ±2.2), counters with reflective tops along the walls and an
# island or a partition that leaves corridors of about 0.9 m; one counter per layout has a polished (mirroring) top.
# Conventions as in lab.yaml.
name: kitchen
size_m: [6.0, 4.4]
wall_height_m: 2.6
floor: {rgb1: [0.62, 0.58, 0.52], rgb2: [0.50, 0.46, 0.42], checker_m: 0.3}
wall_rgba: [0.90, 0.88, 0.84, 1.0]
start_distance_m: [1.4, 3.2]
layouts:
  layout_1:
    furniture:
      - {name: counter_back, type: counter, pos: [0.0, 1.9], yaw_deg: -90, size: [0.6, 3.6, 0.9], polished: true}
      - {name: counter_side, type: counter, pos: [-2.7, 0.0], yaw_deg: 0, size: [0.6, 2.4, 0.9]}
      - {name: island, type: counter, pos: [0.2, 0.1], yaw_deg: 0, size: [1.6, 0.8, 0.9]}
      - {name: shelf_a, type: shelf, pos: [2.8, -0.6], yaw_deg: 180, size: [0.4, 1.0, 1.9], levels: [0.45, 0.95, 1.35]}
      - {name: stool_a, type: stool, pos: [0.6, -0.8], yaw_deg: 0, size: [0.35, 0.35, 0.5]}
      - {name: stool_b, type: stool, pos: [-0.2, -0.8], yaw_deg: 0, size: [0.35, 0.35, 0.5]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: island_mid, support: island, offset: [0.4, -0.2], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: counter_back, support: counter_back, offset: [0.1, 0.8], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, 0.2], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
  layout_2:
    furniture:
      - {name: counter_back, type: counter, pos: [-0.6, 1.9], yaw_deg: -90, size: [0.6, 4.8, 0.9]}
      - {name: counter_front, type: counter, pos: [0.6, -1.9], yaw_deg: 90, size: [0.6, 4.8, 0.9], polished: true}
      - {name: partition, type: wall, pos: [-0.4, 0.35], yaw_deg: 0, size: [3.0, 0.1, 1.2]}
      - {name: shelf_a, type: shelf, pos: [-2.8, -0.9], yaw_deg: 0, size: [0.4, 1.0, 1.9], levels: [0.4, 0.9, 1.35]}
      - {name: stool_a, type: stool, pos: [2.4, 0.6], yaw_deg: 10, size: [0.35, 0.35, 0.45]}
      - {name: table_a, type: table, pos: [2.3, -0.5], yaw_deg: 0, size: [0.7, 0.7, 0.75]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: table_mid, support: table_a, offset: [0.0, 0.1], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: counter_front, support: counter_front, offset: [0.1, -0.5], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, 0.2], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
  layout_3:
    furniture:
      - {name: counter_back, type: counter, pos: [0.3, 1.9], yaw_deg: -90, size: [0.6, 3.0, 0.9]}
      - {name: counter_side, type: counter, pos: [2.7, 0.3], yaw_deg: 180, size: [0.6, 2.6, 0.9]}
      - {name: island, type: counter, pos: [-0.6, 0.0], yaw_deg: 90, size: [1.8, 0.7, 0.9], polished: true}
      - {name: shelf_a, type: shelf, pos: [-1.8, -2.0], yaw_deg: 90, size: [0.4, 1.0, 1.9], levels: [0.4, 0.9, 1.4]}
      - {name: stool_a, type: stool, pos: [-2.2, 1.0], yaw_deg: 0, size: [0.35, 0.35, 0.5]}
      - {name: chair_a, type: chair, pos: [1.2, -1.6], yaw_deg: 90, size: [0.45, 0.45, 0.45], back_m: 0.45}
      - {name: table_a, type: table, pos: [1.2, -0.9], yaw_deg: 0, size: [0.9, 0.7, 0.75]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: island_mid, support: island, offset: [0.2, 0.1], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: counter_side, support: counter_side, offset: [0.1, -0.6], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, -0.2], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
