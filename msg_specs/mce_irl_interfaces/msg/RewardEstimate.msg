# Reward predicted by a learned reward model for one step.
std_msgs/Header header
uint64 episode_id
uint32 step
float64 reward
# Identifies the RewardModel that produced this estimate.
string reward_model_id
