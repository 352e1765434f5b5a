# A tracked image point. header.stamp is the stamp of the image the point refers to,
# header.frame_id that image's optical frame.
std_msgs/Header header
# Pixel coordinates (x right, y down; the centre of the top-left pixel is 0,0).
float64 x
float64 y
# False when the tracker has lost the point (occluded, out of view or failed checks).
bool visible
# Tracker confidence in [0, 1].
float32 confidence
# Identifier of the operator query this track answers (increments on every new query).
uint32 query_id
