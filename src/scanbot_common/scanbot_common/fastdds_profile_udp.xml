<?xml version="1.0" encoding="UTF-8"?>
<!--
  ScanBot Fast DDS profile for a node the launcher respawns after it died: UDPv4 only, no
  shared memory. A process killed with SIGKILL leaves its shared-memory port behind, and the
  restarted participant (which gets the same participant id, so the same port) can fail to
  open it ("[RTPS_TRANSPORT_SHM Error] Failed init_port fastrtps_port<N>: open_and_lock_file
  failed", eProsima/Fast-DDS#2003, #5737, #6117): then the others keep sending to that port and
  the new node hears nothing (found by the kill table: a respawned global policy never received
  the mission's requests). Over UDP loopback it hears everything, at the cost of fragmenting
  large messages. Exported by scanbot_common.dds.respawn_environment() as
  FASTRTPS_DEFAULT_PROFILES_FILE.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>scanbot_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="scanbot_participant_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>scanbot_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
