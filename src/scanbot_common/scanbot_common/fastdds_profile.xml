<?xml version="1.0" encoding="UTF-8"?>
<!--
  ScanBot Fast DDS profile. The default 512 KiB shared-memory segment makes Fast DDS fall back
  to UDP fragments for 640x480 float images and 50k-point clouds (about half are lost at 30 Hz,
  see docs/benchmarks.md). A 16 MiB segment keeps them on shared memory; UDPv4 stays available
  for peers on other hosts. Exported by scanbot_common.dds.node_environment() as
  FASTRTPS_DEFAULT_PROFILES_FILE.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>scanbot_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <maxMessageSize>16777216</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>scanbot_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="scanbot_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>scanbot_shm</transport_id>
        <transport_id>scanbot_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
