<?xml version="1.0" encoding="UTF-8"?>
<!-- DAROM on-ramp road, nodes (plain XML for netconvert; see darom/scenario/network.py).
     Geometry contract (darom/spec.py): the road runs along +x from x = 0; the merge
     section spans x = 107 .. 383 m; the road ends at x = 629 m. Lanes are 3.2 m wide.
     radius="0" keeps the junctions point-sized, so every edge keeps its full length. -->
<nodes>
    <node id="upstream_start" x="0.0" y="9.6" type="dead_end"/>
    <node id="ramp_start" x="50.4" y="-11.2" type="dead_end"/>
    <node id="merge_start" x="107.0" y="8.0" type="priority" radius="0"/>
    <node id="merge_end" x="383.0" y="8.0" type="priority" radius="0"/>
    <node id="road_end" x="629.0" y="9.6" type="dead_end"/>
</nodes>
