# A universally unique identifier (RFC 4122), 16 bytes; ROS 2 actions name their goals with it.
uint8[16] uuid
