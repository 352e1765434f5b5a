# A 2D grid of occupancy (ROS 2 nav_msgs/OccupancyGrid).

std_msgs/Header header

nav_msgs/MapMetaData info

# Row-major from cell (0, 0); 0..100 the probability of occupancy, -1 unknown.
int8[] data
