<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for hydro-rig across two hosts (docs/deployment.md): one copy per host, with
  @HOST_ADDRESS@ its own address on the link and @PEER_ADDRESS@ the other host's, e.g.

    sed -e s/@HOST_ADDRESS@/192.168.50.1/ -e s/@PEER_ADDRESS@/192.168.50.2/ \
        config/fastdds_two_hosts.xml > ~/fastdds_plant_host.xml

  loaded through FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE, with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (rmw_fastrtps then leaves discovery to this profile).

  - transports: UDPv4 only, bound to the link's address (interfaceWhiteList), no shared memory
    and no builtin transports: every datagram, between the nodes of one host too, goes through
    the interface named here, and no other interface of the host sees any.
  - initialPeers: this host and the other one, unicast (no multicast needed on the link):
    each participant announces itself to every participant port of both addresses.
  - initialAnnouncements, leaseAnnouncement, heartbeatPeriod: as config/fastdds_localhost.xml.
  - leaseDuration: 10 s, so that a link down for a few seconds (a pulled cable) keeps every
    peer matched; the command watchdog, not discovery, is what reacts to the gap.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hydro_udp_link</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>@HOST_ADDRESS@</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="hydro_two_hosts_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hydro_udp_link</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>@HOST_ADDRESS@</address>
              </udpv4>
            </locator>
            <locator>
              <udpv4>
                <address>@PEER_ADDRESS@</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period>
                <sec>0</sec>
                <nanosec>25000000</nanosec>
              </period>
            </initialAnnouncements>
            <leaseDuration>
              <sec>10</sec>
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
