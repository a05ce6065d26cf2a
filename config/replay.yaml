# replay node parameters (mce_irl_ros/nodes/replay.py;
# `replay BAG [--rate R] [--loop] [--topics T ...]` or `replay --ros-args --params-file config/replay.yaml`).
replay:
  ros__parameters:
    bag: ""                     # bag directory or .mcap file (required; or the first CLI argument)
    rate: 1.0                   # playback speed factor
    loop: false                 # start over at the end, forever
    topics: []                  # absolute topic names to replay; [] = all
    wait_for_subscribers: 1     # N: start once >= N subscriptions are known and all are matched;
                                # or a list of topics ['/transition:1', ...]; 0 = start at once
    wait_timeout_s: 0.0         # start anyway after this long; 0 = wait forever
    exit_when_done: true
    ack_timeout_s: 5.0          # after the last message, wait for subscribers' acknowledgements
    executor: events            # events | single
