# Joint-space command from the whole-body controller to the robot bridge. All arrays have
# the length of `name`; the bridge maps joints by name to motor indices.
std_msgs/Header header
string[] name
# Target position (rad), target velocity (rad/s) and feed-forward torque (N m).
float64[] position
float64[] velocity
float64[] effort
# Motor PD gains: stiffness (N m / rad) and damping (N m s / rad).
float64[] kp
float64[] kd
