<?xml version="1.0" encoding="UTF-8"?>
<!--
  The Fast DDS profiles of every loop process (blade_ros.dds_memory): what rmw_fastrtps 8.4
  sets itself, except that every data reader frees a sample's payload once it is taken.

  rmw_fastrtps gives each reader the history memory policy PREALLOCATED_WITH_REALLOC: a
  payload of the reader's pool grows to the largest sample it ever held and stays that size
  until the process exits, so a peer's few 80 MB messages cost the process hundreds of MB for
  good. DYNAMIC (Fast DDS's DYNAMIC_RESERVE_MEMORY_MODE) allocates each payload at its
  sample's size and frees it when the sample is taken. (PREALLOCATED would bound a payload at
  the type's size, but for types with unbounded sequences, as the loop's are, that size is a
  few bytes: it would drop every loop message. DYNAMIC_REUSABLE keeps grown payloads too.)

  rmw_fastrtps reads these only with RMW_FASTRTPS_USE_QOS_FROM_XML=1; then it leaves every
  setting below to the profiles, so they repeat what it would set: synchronous publication,
  no data sharing, PREALLOCATED_WITH_REALLOC for writers and for the discovery endpoints.
  The ROS QoS (history, depth, reliability, durability ...) is still applied by rmw.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="blade_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
        <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="blade_writer" is_default_profile="true">
    <qos>
      <publishMode>
        <kind>SYNCHRONOUS</kind>
      </publishMode>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
  </data_writer>
  <data_reader profile_name="blade_reader" is_default_profile="true">
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
</profiles>
