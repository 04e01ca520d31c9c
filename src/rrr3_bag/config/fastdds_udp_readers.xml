<?xml version="1.0" encoding="UTF-8" ?>
<!-- rrr3_bag's recorder: its readers receive over UDP (any interface the participant's UDP transport
     allows), never over Fast DDS's shared memory, so that a stopped recorder cannot hold a publisher. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_reader profile_name="rrr3_udp_reader" is_default_profile="true">
      <unicastLocatorList>
        <locator><udpv4/></locator>
      </unicastLocatorList>
    </data_reader>
  </profiles>
</dds>
