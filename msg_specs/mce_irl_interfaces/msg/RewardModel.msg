# A learned tabular reward, published by the learner (latched / transient-local).
std_msgs/Header header
string reward_model_id
# e.g. "mce_irl", "me_irl".
string algorithm
string task
uint32 num_states
uint32 num_actions
# Reward values flattened row-major; reshape with `shape`
# (e.g. [num_states] for R(s), [num_states, num_actions] for R(s,a),
#  [num_states, num_actions, num_states] for R(s,a,s')).
float64[] reward
uint32[] shape
# State discretisation grid: per-dimension lower/upper bounds and bin counts.
float64[] grid_low
float64[] grid_high
uint32[] grid_bins
# Number of discrete action bins (per action dimension).
uint32 num_action_bins
float64 discount
# Planning horizon (0 = infinite horizon).
uint32 horizon
# Free-form JSON with anything else (hyperparameters, training stats).
string metadata_json
