<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for hydro-rig: every participant stays on this machine and discovers its
  peers quickly.  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE
  (scripts/env.sh, tests/conftest.py).  Use it together with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
  with which rmw_fastrtps drops the multicast locators and sends discovery to 127.0.0.1 only.

  - transports: shared memory for data between processes on this host, plus UDPv4 restricted
    to the loopback interface (discovery, and data the SHM transport cannot carry), instead of
    the builtin UDPv4 on every interface: all receiving sockets are bound to 127.0.0.1.  (Fast DDS
    still opens two send-only sockets, on 0.0.0.0 and the host's address, for the any-address
    locator that rmw adds in LOCALHOST mode; every datagram goes to 127.0.0.1 all the same,
    checked with strace.)  Discovery is sent to 127.0.0.1 for participant ids 0..31 of the
    domain, with or without this profile (measured), so up to 32 participants per domain.
  - initialAnnouncements: a new participant announces itself 20 times every 25 ms instead of
    5 times every 100 ms: the same 0.5 s window, sooner.  Do not shorten the window: 5 x 20 ms
    (0.1 s) left peers unmatched until the next periodic announcement in most runs.
  - leaseAnnouncement: periodic announcements every 1 s instead of 3 s, so that a missed initial
    exchange costs at most about a second.
  - leaseDuration: 4 s instead of 20 s, so that a killed process's endpoints leave discovery
    within 4 s instead of counting as matched peers of the next run for 20 s.
  - heartbeatPeriod of every data writer: 100 ms instead of 3 s.  A reliable reader delivers in
    order, so a sample it missed while matching (a transient-local announcement published by a
    node that has just started, hydro_msgs_py.arbitration) holds back every later one until the
    writer's next heartbeat: with 3 s a new controller's commands were refused for 2 s.
  Measured with scripts/dds_discovery_check.py (two processes, rclpy.init() to publisher
  matched, 30 runs each): median 201 ms, max 217 ms with this profile; median 232 ms, max 287 ms
  with Fast DDS's defaults.  Matching time is mostly node and endpoint creation, not announcements.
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
              <count>20</count>
              <period>
                <sec>0</sec>
                <nanosec>25000000</nanosec>
              </period>
            </initialAnnouncements>
            <leaseDuration>
              <sec>4</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <data_writer profile_name="hydro_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
