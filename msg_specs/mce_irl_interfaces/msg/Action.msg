# Action command for a given step.
std_msgs/Header header
uint64 episode_id
uint32 step
float64[] action
