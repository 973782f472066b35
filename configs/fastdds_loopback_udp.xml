<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS over UDP on the loopback interface only, without shared memory.

     For processes on one machine that may be killed and restarted beside running peers: Fast DDS 2.14's shared-memory
     transport can leave such a restarted process matched but without data (eProsima/Fast-DDS#5053). Use with
       ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT FASTRTPS_DEFAULT_PROFILES_FILE=configs/fastdds_loopback_udp.xml
     (under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps replaces the transports of this profile with its own
     shared memory and UDP). Discovery is unicast to 127.0.0.1, to the ports of participant ids 0 to 39 of the domain;
     nothing leaves the machine. The test suite runs with it (tests/conftest.py). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <maxInitialPeersRange>40</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loopback_udp" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>loopback_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
  <!-- Service response writers (rmw_fastrtps takes the publisher profile named "service" for them, ros2/rmw_fastrtps
       #704): a response waits up to max_blocking_time for the client's response reader. With the default 100 ms, a
       simulator under load executed /sim/apply_wrench and then logged "failed to send response (timeout): client will
       not receive response", and the demo's push step timed out (two fresh-clone runs). -->
  <publisher profile_name="service">
    <qos>
      <reliability>
        <max_blocking_time><sec>2</sec></max_blocking_time>
      </reliability>
    </qos>
  </publisher>
</profiles>
