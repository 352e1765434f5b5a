# A DDS entity identifier as rmw exposes it (16 bytes since ROS 2 Iron).
char[16] data
