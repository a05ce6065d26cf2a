<?xml version="1.0" encoding="UTF-8" ?>
<!-- mce_irl_ros package data (mce_irl_ros/ros/fastdds_profile.xml): the node processes' profile WITHOUT the reader
     sample limit of fastdds_profile_bounded.xml (the other nodes' default), used by mce_irl_ros.ros.dds.configure_dds
     for the recorder (dds.UNBOUNDED_BY_DEFAULT) and for every node when MCE_IRL_ROS_FASTDDS_PROFILE=unbounded, which sets FASTRTPS_DEFAULT_PROFILES_FILE to this file and RMW_FASTRTPS_USE_QOS_FROM_XML=1 (unless the user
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
     durability, deadline, lifespan, liveliness) still comes from the node's code in either mode. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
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
</profiles>
