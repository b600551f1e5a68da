<?xml version="1.0" encoding="UTF-8" ?>
<!-- mucaslam's default Fast DDS profile: a 32 MB shared-memory segment (the default one holds about one
     640x480 image, and images beyond it fall back to UDP fragments and get lost or delayed) plus UDPv4 for
     other hosts; no built-in transports. Used by 'mucaslam ros2' unless FASTDDS_DEFAULT_PROFILES_FILE is set. -->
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
