<?xml version="1.0" encoding="UTF-8" ?>
<!-- rrr3_bag's recorder: its participant receives over UDP (any interface its UDP transport allows), never
     over Fast DDS's shared memory, so that a stopped recorder cannot hold a publisher. Its own sends keep
     the transports the RMW gives it. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="rrr3_udp_participant" is_default_profile="true">
      <rtps>
        <defaultUnicastLocatorList>
          <locator><udpv4/></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
