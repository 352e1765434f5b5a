# 6D targets for the three tracked points of the G1: the eyes (head_track) and both hands
# (left_hand_track, right_hand_track), expressed in header.frame_id (normally "world").
# A node that plans camera poses converts them through the fixed camera -> head_track
# transform of the URDF before publishing.
uint8 SOURCE_NAVIGATION=0
uint8 SOURCE_REACHING=1
uint8 SOURCE_TELEOP=2
uint8 SOURCE_HOLD=3

std_msgs/Header header
geometry_msgs/Pose head
geometry_msgs/Pose left_hand
geometry_msgs/Pose right_hand
# Which producer made these targets (one of SOURCE_*).
uint8 source
