# Lockstep simulation (tests/sim/README.md, "Lockstep"): one loop of a node tells the simulator how far
# it has got, so simulated time advances only as fast as the slowest loop in the graph.
#
# A periodic loop (a node's Rate) sends one after each tick: it has done all its work for the
# /clock times before next_wake and does nothing more until /clock reaches next_wake.
# An event loop (one that answers every sample of a topic, e.g. the point tracker's images) sends
# one after each answer: done_at is the header stamp of the sample it has just answered.
# A receive loop (a subscription whose inputs the node's ticks must see, e.g. the controller's
# wbc/targets) is an event loop that answers a sample by taking it in ("/whole_body_controller:in/wbc/targets").

# The node's fully qualified name and the loop's name, "/point_tracker:images".
string loop_name
# Periodic: the /clock time at which the tick finished. Event: the stamp of the answered sample.
builtin_interfaces/Time done_at
# Periodic: the /clock time of the next tick. Event: zero.
builtin_interfaces/Time next_wake
# Event loops: the topic whose samples they answer, as the simulator names it ("nav_camera/image_raw").
# Empty for periodic loops.
string trigger_topic
# Event loops answering a topic without stamps (unitree_hg/LowState): the answered sample's counter
# (LowState.tick), which then names it instead of done_at. 0 otherwise.
uint32 answered_tick
# How far (simulated seconds) the simulator may run past next_wake (periodic) or past the stamp of an
# unanswered sample (event) before it waits for this loop.
float64 deadline_s
# The stamped samples the node published since its previous acknowledgement (topic as the simulator
# names it, "wbc/targets", and the sample's header stamp, pairwise): the simulator waits until every
# receive loop of such a topic has taken in a sample stamped at least that.
string[] published_topics
builtin_interfaces/Time[] published_stamps
