<?xml version="1.0" encoding="UTF-8" ?>
<!-- mucaslam's Fast DDS profile under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (one machine, the tests):
     fastdds.xml with UDPv4 held to 127.0.0.1, so that no discovery or data packet leaves loopback. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>mucaslam_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>mucaslam_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="mucaslam" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>mucaslam_shm</transport_id>
          <transport_id>mucaslam_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
