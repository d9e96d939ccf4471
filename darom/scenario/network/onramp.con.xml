<?xml version="1.0" encoding="UTF-8"?>
<!-- DAROM on-ramp road, connections. The ramp feeds merge lane 0 (the acceleration
     lane), upstream lane j continues as merge lane j + 1, merge lane k >= 1 continues as
     downstream lane k - 1; merge lane 0 has no outgoing connection, so it dead-ends at
     x = 383 m. -->
<connections>
    <connection from="ramp" to="merge" fromLane="0" toLane="0"/>
    <connection from="upstream" to="merge" fromLane="0" toLane="1"/>
    <connection from="upstream" to="merge" fromLane="1" toLane="2"/>
    <connection from="upstream" to="merge" fromLane="2" toLane="3"/>
    <connection from="upstream" to="merge" fromLane="3" toLane="4"/>
    <connection from="upstream" to="merge" fromLane="4" toLane="5"/>
    <connection from="merge" to="downstream" fromLane="1" toLane="0"/>
    <connection from="merge" to="downstream" fromLane="2" toLane="1"/>
    <connection from="merge" to="downstream" fromLane="3" toLane="2"/>
    <connection from="merge" to="downstream" fromLane="4" toLane="3"/>
    <connection from="merge" to="downstream" fromLane="5" toLane="4"/>
</connections>
