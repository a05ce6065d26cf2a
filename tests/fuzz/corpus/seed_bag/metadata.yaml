rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 9
  starting_time:
    nanoseconds_since_epoch: 1000000000
  message_count: 10
  topics_with_message_count:
  - topic_metadata:
      name: /transition
      type: mce_irl_interfaces/msg/Transition
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_3281a05600884a301d59ab233c1f97b3a8c4fa7f6020d1b7ba49699a698d8e8e
    message_count: 3
  - topic_metadata:
      name: /action
      type: mce_irl_interfaces/msg/Action
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_abd268481b119ffb70591e12b8f3f04290acefea82b8c773213e5c6b4f45d357
    message_count: 3
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 3
  - topic_metadata:
      name: /episode_event
      type: mce_irl_interfaces/msg/EpisodeEvent
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_3a0ea0f497284a8887de5144f9968eb5e01ad6e85d77956fc118c3e82ba11043
    message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - seed_bag_0.mcap
  files:
  - path: seed_bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1000000000
    duration:
      nanoseconds: 9
    message_count: 10
  custom_data:
    mce_irl_ros.task: point_mass
    mce_irl_ros.status: complete
    mce_irl_ros.writer: mce_irl_ros.io.bag
  ros_distro: jazzy
