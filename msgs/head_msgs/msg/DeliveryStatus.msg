# Where the delivery is, published by the arbiter whenever the phase changes and at a steady rate.
uint8 PHASE_IDLE=0
uint8 PHASE_NAVIGATING=1
uint8 PHASE_TRANSITION=2
uint8 PHASE_REACHING=3
uint8 PHASE_SUCCEEDED=4
uint8 PHASE_FAILED=5
uint8 PHASE_STOPPED=6

std_msgs/Header header
uint8 phase
# Human-readable reason or progress note.
string detail
# Distance from the active hand (or the head, while navigating) to the goal, metres.
float32 distance_m
