<?xml version="1.0" encoding="UTF-8" ?>
<!-- mce_irl_ros package data (mce_irl_ros/ros/fastdds_profile_bounded.xml): the DEFAULT profile of every node
     process but the recorder's (dds.UNBOUNDED_BY_DEFAULT), fastdds_profile.xml with a sample limit on the data
     topics' readers, used by mce_irl_ros.ros.dds.configure_dds unless MCE_IRL_ROS_FASTDDS_PROFILE=unbounded
     (fastdds_profile.xml) or =0 (none); =bounded gives it to the recorder too.
     A refused sample waits in its writer: a writer must wait for the acknowledgements before it exits (the
     simulator's ack_timeout_s; tests/faults/test_shutdown_drain.py), and a writer killed -9 loses it (hence the
     recorder's default), see docs/reliability.md. configure_dds
     sets FASTRTPS_DEFAULT_PROFILES_FILE to this file and RMW_FASTRTPS_USE_QOS_FROM_XML=1 (unless the user
     set either, or RMW_FASTRTPS_PUBLICATION_MODE; see docs/reliability.md "Bounded memory under floods").

     With RMW_FASTRTPS_USE_QOS_FROM_XML=1, rmw_fastrtps (Jazzy, 8.4) stops overriding four things and takes them
     from this profile (or Fast DDS's defaults where the profile is silent); everything here except the data
     readers' history memory policy repeats what rmw_fastrtps sets by default:
       * writers' publish mode: rmw uses RMW_FASTRTPS_PUBLICATION_MODE, default SYNCHRONOUS -> SYNCHRONOUS here;
       * writers' and readers' history memory policy: rmw forces PREALLOCATED_WITH_REALLOC -> kept for writers;
         readers get DYNAMIC (a payload is allocated per sample and freed when the sample is taken, so a flood of
         large samples does not stay resident in the reader's payload pool);
       * data sharing: rmw turns it off for every writer and reader -> OFF here (Fast DDS's default is AUTO);
       * the builtin (discovery) endpoints' history memory: rmw forces PREALLOCATED_WITH_REALLOC (discovery
         messages over 5000 bytes) -> PREALLOCATED_WITH_REALLOC here.
     The same defaults apply to service / client readers and writers. ROS QoS (history, depth, reliability,
     durability, deadline, lifespan, liveliness) still comes from the node's code in either mode.
     Not what rmw_fastrtps sets: a sample limit for the readers of the contract's data topics (resourceLimitsQos,
     below; Fast DDS's default is 5000 samples, the ROS depth bounding a KEEP_LAST history) and intra-process
     delivery off (Fast DDS's default FULL). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <!-- No intra-process shortcut: a writer and a reader in one process talk through the transport like any other
       pair. With the sample limit below, Fast DDS's intra-process delivery lost the samples a reader
       refused for good (a burst of 60 to a reader in the same process: 16 arrived, the rest never; through the
       transport all 60, in 0.2 s). Each node runs in its own process, so this costs the nodes nothing. -->
  <library_settings>
    <intraprocess_delivery>OFF</intraprocess_delivery>
  </library_settings>
  <participant profile_name="mce_irl_ros_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
        <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
        <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="mce_irl_ros_default_writer" is_default_profile="true">
    <qos>
      <publishMode><kind>SYNCHRONOUS</kind></publishMode>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
  </data_writer>
  <data_reader profile_name="mce_irl_ros_default_reader" is_default_profile="true">
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <!-- The contract's data topics (mce_irl_ros.ros.dds.LIMITED_TOPICS; rmw_fastrtps gives a reader the profile named
       after its ROS topic, else the default above, so a namespaced topic gets the default): the default reader's
       settings plus a sample limit. Such a reader holds at most 8 samples at once (received and not yet taken by
       the node, or being reassembled from fragments, + 1 extra), whatever the ROS depth: the bound on what a flood
       of large samples can leave waiting in it (~9 x the sample size; Fast DDS has no byte limit per reader). A
       sample that arrives while 8 wait is neither stored nor acknowledged, so a reliable writer sends it again
       later: nothing is overwritten in the reader, the writer's own history (KEEP_LAST 1000 for these topics) is
       the buffer (a BEST_EFFORT reader loses it). See docs/reliability.md "Bounded memory under floods". -->
  <data_reader profile_name="/transition">
    <topic>
      <resourceLimitsQos>
        <max_samples>8</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>8</max_samples_per_instance>
        <allocated_samples>8</allocated_samples>
        <extra_samples>1</extra_samples>
      </resourceLimitsQos>
    </topic>
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_reader profile_name="/observation">
    <topic>
      <resourceLimitsQos>
        <max_samples>8</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>8</max_samples_per_instance>
        <allocated_samples>8</allocated_samples>
        <extra_samples>1</extra_samples>
      </resourceLimitsQos>
    </topic>
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_reader profile_name="/action">
    <topic>
      <resourceLimitsQos>
        <max_samples>8</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>8</max_samples_per_instance>
        <allocated_samples>8</allocated_samples>
        <extra_samples>1</extra_samples>
      </resourceLimitsQos>
    </topic>
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_reader profile_name="/episode_event">
    <topic>
      <resourceLimitsQos>
        <max_samples>8</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>8</max_samples_per_instance>
        <allocated_samples>8</allocated_samples>
        <extra_samples>1</extra_samples>
      </resourceLimitsQos>
    </topic>
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_reader profile_name="/evaluation/true_reward">
    <topic>
      <resourceLimitsQos>
        <max_samples>8</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>8</max_samples_per_instance>
        <allocated_samples>8</allocated_samples>
        <extra_samples>1</extra_samples>
      </resourceLimitsQos>
    </topic>
    <qos>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
</profiles>
