# Time since the epoch (or since simulation start when use_sim_time is set).
int32 sec
uint32 nanosec
