# One environment step (s, a, s') as published by the simulator and recorded into bags.
std_msgs/Header header
uint64 episode_id
uint32 step
float64[] state
float64[] action
float64[] next_state
# True environment reward if the simulator knows it, else NaN.
# EVALUATION ONLY: IRL learners must never read this field.
float64 reward
# Terminal state reached (MDP termination).
bool done
# Episode cut by a time limit / external stop (not an MDP termination).
bool truncated
