# Published on the DDS topic `ros_discovery_info` by every participant: the nodes it hosts
# (`ros2 node list` reads it).
Gid gid
NodeEntitiesInfo[] node_entities_info_seq
