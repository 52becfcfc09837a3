<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for a robot LAN: one named interface, unicast discovery to a fixed list of
     peers (the map server and the robots), no multicast (Wi-Fi multicast is unreliable and
     floods the air). Replace the interface and the addresses with yours, then
       export CYCLONEDDS_URI=file:///etc/fabmap/cyclonedds-lan.xml
     on the server and on every robot. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="wlan0"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <!-- A vocabulary of 10,000 SIFT words is 5 MB: let large samples through. -->
      <MaxMessageSize>65500B</MaxMessageSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>64</MaxAutoParticipantIndex>
      <Peers>
        <Peer Address="192.168.10.1"/>   <!-- map server -->
        <Peer Address="192.168.10.21"/>  <!-- robot 1 -->
        <Peer Address="192.168.10.22"/>  <!-- robot 2 -->
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
