<?xml version="1.0" encoding="UTF-8"?>
<!-- The ROS-backed agent's Fast DDS profile (robot_agent/backends/ros_memory.py sets it as the
     default unless the operator configured Fast DDS). Memory only: histories and send buffers
     are allocated when needed and reused, instead of preallocated (measured -1.2 MiB RSS on an
     idle agent, bench/ros_agent_memory.py). Nothing here limits sizes, counts, transports or
     discovery: ROS_AUTOMATIC_DISCOVERY_RANGE and the rclpy QoS apply as without it.
     RMW_FASTRTPS_USE_QOS_FROM_XML=1 goes with it (else rmw_fastrtps overrides the memory policy);
     then rmw_fastrtps leaves to the XML what it otherwise sets itself, so the profile sets those
     as rmw_fastrtps (Jazzy) does: synchronous publication, data sharing off (left on, Fast DDS
     would try it for bounded types such as geometry_msgs/Twist). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="robot_agent_participant" is_default_profile="true">
      <rtps>
        <allocation>
          <send_buffers>
            <preallocated_number>1</preallocated_number>
            <dynamic>true</dynamic>
          </send_buffers>
        </allocation>
        <builtin>
          <readerHistoryMemoryPolicy>DYNAMIC_REUSABLE</readerHistoryMemoryPolicy>
          <writerHistoryMemoryPolicy>DYNAMIC_REUSABLE</writerHistoryMemoryPolicy>
        </builtin>
      </rtps>
    </participant>
    <publisher profile_name="robot_agent_publisher" is_default_profile="true">
      <qos>
        <publishMode>
          <kind>SYNCHRONOUS</kind>
        </publishMode>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </publisher>
    <subscriber profile_name="robot_agent_subscriber" is_default_profile="true">
      <qos>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </subscriber>
  </profiles>
</dds>
