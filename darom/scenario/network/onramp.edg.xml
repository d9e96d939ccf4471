<?xml version="1.0" encoding="UTF-8"?>
<!-- DAROM on-ramp road, edges. spreadType="center" with an explicit shape places the
     lane centres exactly: merge-section lane k at y = 3.2 k (lane 0 = acceleration lane
     at y = 0); upstream lane j at y = 3.2 (j + 1); downstream lane m at y = 3.2 (m + 1).
     Speed limit 30 m/s (108 km/h) on every edge: a DAROM decision, the paper is silent. -->
<edges>
    <edge id="upstream" from="upstream_start" to="merge_start" numLanes="5" width="3.2" speed="30.0"
          spreadType="center" shape="0.0,9.6 107.0,9.6"/>
    <edge id="ramp" from="ramp_start" to="merge_start" numLanes="1" width="3.2" speed="30.0"
          spreadType="center" shape="50.4,-11.2 95.0,0.0 107.0,0.0"/>
    <edge id="merge" from="merge_start" to="merge_end" numLanes="6" width="3.2" speed="30.0"
          spreadType="center" shape="107.0,8.0 383.0,8.0"/>
    <edge id="downstream" from="merge_end" to="road_end" numLanes="5" width="3.2" speed="30.0"
          spreadType="center" shape="383.0,9.6 629.0,9.6"/>
</edges>
