# Episode lifecycle marker.
std_msgs/Header header
uint8 START=0
uint8 END=1
uint8 TRUNCATED=2
# One of START, END, TRUNCATED.
uint8 event
uint64 episode_id
# Number of steps taken so far (0 at START).
uint32 steps
# Sum of true rewards over the episode (NaN if unknown; evaluation only).
float64 episode_return
# Seed the episode was reset with.
uint64 seed
