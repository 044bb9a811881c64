<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a node that the supervisor restarted after a crash
  (rmlgs_ros/supervisor/isolation.py): what ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST sets up in
  rmw_fastrtps (no multicast, localhost as the initial peer, 32 participants), with UDP alone
  instead of shared memory and UDP.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rmlgs_udp_localhost</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="rmlgs_udp_localhost" is_default_profile="true">
      <rtps>
        <builtin>
          <metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports><transport_id>rmlgs_udp_localhost</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
