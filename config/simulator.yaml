# simulator node parameters (mce_irl_ros/nodes/simulator.py;
# `simulator --ros-args --params-file config/simulator.yaml [-p name:=value ...]`). Defaults shown.
simulator:
  ros__parameters:
    task: point_mass            # point_mass | a gymnasium env id with a Box action space (seals/Hopper-v1,
                                # seals/Swimmer-v1, ...; tasks/gym_task.py)
    model_path: ""              # MJCF of the point-mass task; "" = packaged tasks/assets/point_mass.xml
    episode_length: 50          # control steps per episode (fixed; last transition truncated=true);
                                # 0 = the task's own (a gymnasium env's TimeLimit: seals 1000)
    seed: 0                     # episode k is reset with seed + k; -1 = OS entropy
    num_episodes: 0             # episodes to run to their END; 0 = forever
    first_episode_id: 0         # id of the first episode (+1 each); -1 = microseconds since the epoch
                                # (a restarted simulator never reuses ids; docs/reliability.md)
    mode: lockstep              # lockstep (step on the action for the current step) | realtime (timer)
    control_rate: 0.0           # realtime: steps per simulated second; 0 = 1 / control_dt (10 Hz)
    real_time_factor: 1.0       # realtime: the timer runs at control_rate * real_time_factor Hz
    exit_when_done: true        # exit after num_episodes (else idle and keep serving simulator/reset)
    action_timeout_s: 1.0       # lockstep: re-publish the observation if no valid action comes in time;
                                # realtime: the latest action expires (then 'stay'); 0 = never
    wait_for_subscribers: 1     # lockstep start condition: N action publishers + N observation subscribers,
                                # or a list of topics ['action', 'transition:1', ...] (matched peers)
    match_timeout_s: 3.0        # also wait (up to this long) until every discovered endpoint is matched
    wait_for_recorder: false    # also wait for >= 1 subscriber on 'transition' (set true with a recorder)
    pause_when_unmatched: false # lockstep: hold the run while a start condition is unmet (e.g. the
                                # recorder died and was unmatched, ~3 s) and resume when it is met again
    evaluation: false           # fill Transition.reward with the true reward (else NaN)
    ack_timeout_s: 5.0          # before exiting, wait up to this long for every subscriber's DDS
                                # acknowledgement of everything published (a recorder gets it all)
    ack_every_episode: false    # also wait at each episode end (bounds a slow subscriber's backlog)
    observation_first: false    # lockstep: publish the next observation before transition/true_reward
                                # (faster; the contract lists transition, true_reward, observation)
    frame_id: world             # header.frame_id
    resend_buffer: 50000        # keep what recorders have not acknowledged (recorder/ack) and re-send
                                # it to a restarted recorder that asks (recorder/resend); 0 = off
    resend_wait_s: 3.0          # answer a resend request once the gap is known, or after this long
    executor: events            # events (rclpy.experimental.EventsExecutor) | single
