<?xml version="1.0" encoding="UTF-8" ?>
<!--
  amsipd's Fast DDS profile (drivers/ros2_control/README.md, "Fast DDS"): UDPv4 on the loopback
  only, the shared-memory transport off. Fast DDS's built-in shared-memory transport keeps
  segments and their locks in /dev/shm (fastdds_port*, sem.fastdds_port*) that a killed process
  (kill -9) never removes; over UDP nothing is left. Used by the ros2_control driver's rclpy
  backend and its stand-in robot through FASTDDS_DEFAULT_PROFILES_FILE (set for the process when
  it is unset; a lab's own file wins). A lab that talks to nodes on other hosts gives its own
  profile (another interface in the allowlist) and ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>amsipd_udpv4_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="amsipd_udpv4_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>amsipd_udpv4_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
