# The open lab: a wide room (10 m × 8 m, origin at its centre, walls at x = ±5, y = ±4).
# Furniture frames: `pos` is the footprint centre on the floor, `yaw_deg` turns the local frame about z.
# Local sizes [sx, sy, h]: for a shelf sx is its depth and its open front faces local +x; a chair's back is at local −x.
# Targets are spheres (`radius_m`) resting on the named `support` item (`level`: shelf board index, `offset`: local xy).
name: lab
size_m: [10.0, 8.0]
wall_height_m: 2.8
floor: {rgb1: [0.55, 0.55, 0.58], rgb2: [0.45, 0.45, 0.48], checker_m: 0.5}
wall_rgba: [0.82, 0.80, 0.74, 1.0]
start_distance_m: [2.0, 4.5]
layouts:
  layout_1:
    furniture:
      - {name: shelf_a, type: shelf, pos: [4.75, 1.0], yaw_deg: 180, size: [0.4, 1.0, 1.8], levels: [0.4, 0.85, 1.3]}
      - {name: table_a, type: table, pos: [1.5, -2.2], yaw_deg: 0, size: [1.2, 0.8, 0.75]}
      - {name: chair_a, type: chair, pos: [0.6, -2.2], yaw_deg: 0, size: [0.45, 0.45, 0.45], back_m: 0.45}
      - {name: stool_a, type: stool, pos: [-1.5, 2.2], yaw_deg: 0, size: [0.35, 0.35, 0.45]}
      - {name: cabinet_a, type: cabinet, pos: [-4.7, -1.0], yaw_deg: 0, size: [0.5, 1.2, 0.9]}
      - {name: table_b, type: table, pos: [-1.0, -2.6], yaw_deg: 90, size: [1.0, 0.7, 0.72]}
      - {name: stool_b, type: stool, pos: [2.8, 2.6], yaw_deg: 20, size: [0.35, 0.35, 0.6]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: table_mid, support: table_a, offset: [0.2, 0.1], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: cabinet_top, support: cabinet_a, offset: [0.1, 0.3], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, -0.2], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
  layout_2:
    furniture:
      - {name: shelf_a, type: shelf, pos: [-1.0, 3.75], yaw_deg: -90, size: [0.4, 1.2, 1.8], levels: [0.35, 0.8, 1.35]}
      - {name: table_a, type: table, pos: [2.5, 0.5], yaw_deg: 30, size: [1.4, 0.8, 0.75]}
      - {name: chair_a, type: chair, pos: [3.6, 0.9], yaw_deg: 200, size: [0.45, 0.45, 0.45], back_m: 0.45}
      - {name: chair_b, type: chair, pos: [1.6, -0.3], yaw_deg: 20, size: [0.45, 0.45, 0.45], back_m: 0.45}
      - {name: stool_a, type: stool, pos: [-2.5, -1.5], yaw_deg: 0, size: [0.35, 0.35, 0.45]}
      - {name: cabinet_a, type: cabinet, pos: [4.7, -2.5], yaw_deg: 180, size: [0.5, 1.4, 0.9]}
      - {name: table_b, type: table, pos: [-3.8, 2.2], yaw_deg: 0, size: [0.8, 0.8, 0.72]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: chair_seat, support: chair_a, offset: [0.05, 0.0], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: cabinet_top, support: cabinet_a, offset: [0.1, -0.2], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, 0.3], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
  layout_3:
    furniture:
      - {name: shelf_a, type: shelf, pos: [-4.75, -2.0], yaw_deg: 0, size: [0.4, 1.0, 1.8], levels: [0.4, 0.9, 1.4]}
      - {name: shelf_b, type: shelf, pos: [2.0, -3.75], yaw_deg: 90, size: [0.4, 1.0, 1.5], levels: [0.4, 0.95]}
      - {name: table_a, type: table, pos: [-0.5, 1.5], yaw_deg: 0, size: [1.6, 0.9, 0.76]}
      - {name: chair_a, type: chair, pos: [-0.5, 0.7], yaw_deg: 90, size: [0.45, 0.45, 0.45], back_m: 0.45}
      - {name: stool_a, type: stool, pos: [3.5, 1.8], yaw_deg: 0, size: [0.35, 0.35, 0.5]}
      - {name: stool_b, type: stool, pos: [-2.8, 0.2], yaw_deg: 45, size: [0.35, 0.35, 0.45]}
      - {name: cabinet_a, type: cabinet, pos: [1.0, 3.7], yaw_deg: -90, size: [0.5, 1.6, 0.95]}
    targets:
      - {name: stool_low, support: stool_a, radius_m: 0.05, rgba: [0.9, 0.1, 0.1, 1]}
      - {name: table_mid, support: table_a, offset: [-0.2, -0.3], radius_m: 0.05, rgba: [0.1, 0.7, 0.2, 1]}
      - {name: cabinet_top, support: cabinet_a, offset: [0.1, 0.4], radius_m: 0.05, rgba: [0.1, 0.3, 0.9, 1]}
      - {name: shelf_high, support: shelf_a, level: 2, offset: [0.14, 0.1], radius_m: 0.05, rgba: [0.95, 0.8, 0.1, 1]}
