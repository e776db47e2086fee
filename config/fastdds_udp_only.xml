<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS with UDPv4 only, without the shared-memory (SHM) transport, for torque_node and the
     processes that talk to it on its host. With SHM, a participant that joins (a `ros2 topic
     echo`, rviz, a recorder, the node's own start) can hold the node's effort publication for
     ~334 ms (Fast DDS's SHM port health check: docs/reliability.md, "A 334 ms silence near a
     start"). Use:
       export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/fastdds_udp_only.xml
       export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET   # not LOCALHOST: there rmw_fastrtps adds SHM back
     Or, without a file, FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (same caveat about LOCALHOST). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_only</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
