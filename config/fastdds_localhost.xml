<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for hydro-rig: every participant stays on this machine and discovers its
  peers quickly.  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE
  (scripts/env.sh, tests/conftest.py).  Use it together with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
  with which rmw_fastrtps drops the multicast locators and sends discovery to 127.0.0.1 only.

  - transports: shared memory for data between processes on this host, plus UDPv4 restricted
    to the loopback interface (discovery, and data the SHM transport cannot carry); the builtin
    transports are off, so no socket is opened on any other interface.
  - maxInitialPeersRange: in LOCALHOST mode discovery is sent to the unicast ports of
    participant ids 0..N-1 on 127.0.0.1; the default N=4 would leave a graph of more than four
    processes (plus the test process's contexts) partly undiscovered.
  - initialAnnouncements: a new participant announces itself every 20 ms for its first 5
    announcements instead of every 100 ms, so that peers match sooner.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hydro_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hydro_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="hydro_localhost_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hydro_shm</transport_id>
          <transport_id>hydro_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>5</count>
              <period>
                <sec>0</sec>
                <nanosec>20000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
