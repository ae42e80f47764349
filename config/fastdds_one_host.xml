<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for a pipeline whose processes share one computer (the
  simulator, the benchmark, a robot whose camera driver and nodes run on one board).

  Shared memory with 16 MiB segments carries a 640x480 rgb8 image (921,600 bytes) in one
  piece; the default 512 KiB segment does not, and such images went over UDP loopback in
  fragments: 14 ms from publish to a reply with reliable QoS, and best-effort lost most of
  them. With this file: 4 ms, nothing lost. UDP stays for discovery and is kept on the
  loopback interface, so nothing leaves the machine.

  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=<this file>. `twoview-servo sim` and
  `twoview-servo bench` set it for their processes unless FASTRTPS_DEFAULT_PROFILES_FILE or
  FASTDDS_DEFAULT_PROFILES_FILE is already set (set it empty to opt out). Not for nodes on
  several machines: the loopback white list keeps the others out.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>twoview_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>twoview_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="twoview_one_host" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>twoview_shm</transport_id>
        <transport_id>twoview_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
