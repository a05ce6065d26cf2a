# Demonstration source spec (issue #32): the point mass recorded as standard ROS types by any
# tool -- JointState (joints x, y; any order, any rate) and Twist commands on /cmd_vel, no
# episode markers (episodes are separated by pauses). Make such a bag with
#   .venv/bin/python scripts/make_standard_bag.py /tmp/demo_bag
# check it with
#   .venv/bin/python -m mce_irl_ros.cli.bag_check --source config/sources/point_mass_joint_state.yaml /tmp/demo_bag
name: point_mass_joint_state
state:                         # -> [x, y, vx, vy], the point mass's observation
  - topic: /joint_states
    type: sensor_msgs/msg/JointState
    field: position
    joints: [x, y]
  - topic: /joint_states
    field: velocity
    joints: [x, y]
action:                        # Twist in m/s -> the [-1, 1]^2 command (max speed 1/0.6 m/s)
  - topic: /cmd_vel
    type: geometry_msgs/msg/Twist
    fields: [linear.x, linear.y]
    scale: 0.6
timing:
  clock: log                   # one clock for both: Twist has no header stamp (with `header`
                               # the JointState stamps would be 2 ms ahead of the Twist log times)
  rate_hz: 10.0                # the task's control step (0.1 s)
  pairing: hold                # latest command / state at each tick...
  tolerance_s: 0.06            # ...at most this old
episodes:
  by: gap
  gap_s: 0.5
  min_steps: 1
tabular:
  dims: [0, 1]
  bins: [12, 12]
  low: [-1.0, -1.0]
  high: [1.0, 1.0]
  actions: king_moves
