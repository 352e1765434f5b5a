# The grid of an OccupancyGrid (ROS 2 nav_msgs/MapMetaData).

# When the map was loaded.
builtin_interfaces/Time map_load_time

# Cell edge (m/cell).
float32 resolution

# Cells along x.
uint32 width

# Cells along y.
uint32 height

# The corner of cell (0, 0) in the map's frame; the grid's x along the pose's x.
geometry_msgs/Pose origin
