<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS pinned to the loopback interface: no multicast, 127.0.0.1 as the only peer.
     For a single machine, the tests and the benchmarks:
       export CYCLONEDDS_URI=file://$PWD/deploy/cyclonedds-loopback.xml -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers><Peer Address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
