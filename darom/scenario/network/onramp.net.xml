<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T13:24:04.754999+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="onramp.nod.xml"/>
        <edge-files value="onramp.edg.xml"/>
        <connection-files value="onramp.con.xml"/>
    </input>

    <output>
        <output-file value=".onramp.net.xml.vykn7wdv.tmp"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <building_defaults>
        <default.lanewidth value="3.2"/>
    </building_defaults>

    <junctions>
        <no-turnarounds value="true"/>
        <junctions.corner-detail value="0"/>
    </junctions>

    <report>
        <no-warnings value="true"/>
    </report>

</netconvertConfiguration>
-->

<net version="1.20" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-11.20,629.00,9.60" origBoundary="0.00,-11.20,629.00,9.60" projParameter="!"/>

    <edge id=":merge_end_0" function="internal">
        <lane id=":merge_end_0_0" index="0" speed="30.00" length="0.10" width="3.20" shape="383.00,3.20 383.00,3.20"/>
        <lane id=":merge_end_0_1" index="1" speed="30.00" length="0.10" width="3.20" shape="383.00,6.40 383.00,6.40"/>
        <lane id=":merge_end_0_2" index="2" speed="30.00" length="0.10" width="3.20" shape="383.00,9.60 383.00,9.60"/>
        <lane id=":merge_end_0_3" index="3" speed="30.00" length="0.10" width="3.20" shape="383.00,12.80 383.00,12.80"/>
        <lane id=":merge_end_0_4" index="4" speed="30.00" length="0.10" width="3.20" shape="383.00,16.00 383.00,16.00"/>
    </edge>
    <edge id=":merge_start_0" function="internal">
        <lane id=":merge_start_0_0" index="0" speed="30.00" length="0.10" width="3.20" shape="107.00,3.20 107.00,3.20"/>
        <lane id=":merge_start_0_1" index="1" speed="30.00" length="0.10" width="3.20" shape="107.00,6.40 107.00,6.40"/>
        <lane id=":merge_start_0_2" index="2" speed="30.00" length="0.10" width="3.20" shape="107.00,9.60 107.00,9.60"/>
        <lane id=":merge_start_0_3" index="3" speed="30.00" length="0.10" width="3.20" shape="107.00,12.80 107.00,12.80"/>
        <lane id=":merge_start_0_4" index="4" speed="30.00" length="0.10" width="3.20" shape="107.00,16.00 107.00,16.00"/>
    </edge>
    <edge id=":merge_start_5" function="internal">
        <lane id=":merge_start_5_0" index="0" speed="30.00" length="0.10" width="3.20" shape="107.00,0.00 107.00,0.00"/>
    </edge>

    <edge id="downstream" from="merge_end" to="road_end" priority="-1" spreadType="center" shape="383.00,9.60 629.00,9.60">
        <lane id="downstream_0" index="0" speed="30.00" length="246.00" width="3.20" shape="383.00,3.20 629.00,3.20"/>
        <lane id="downstream_1" index="1" speed="30.00" length="246.00" width="3.20" shape="383.00,6.40 629.00,6.40"/>
        <lane id="downstream_2" index="2" speed="30.00" length="246.00" width="3.20" shape="383.00,9.60 629.00,9.60"/>
        <lane id="downstream_3" index="3" speed="30.00" length="246.00" width="3.20" shape="383.00,12.80 629.00,12.80"/>
        <lane id="downstream_4" index="4" speed="30.00" length="246.00" width="3.20" shape="383.00,16.00 629.00,16.00"/>
    </edge>
    <edge id="merge" from="merge_start" to="merge_end" priority="-1" spreadType="center">
        <lane id="merge_0" index="0" speed="30.00" length="276.00" width="3.20" acceleration="1" shape="107.00,0.00 383.00,0.00"/>
        <lane id="merge_1" index="1" speed="30.00" length="276.00" width="3.20" shape="107.00,3.20 383.00,3.20"/>
        <lane id="merge_2" index="2" speed="30.00" length="276.00" width="3.20" shape="107.00,6.40 383.00,6.40"/>
        <lane id="merge_3" index="3" speed="30.00" length="276.00" width="3.20" shape="107.00,9.60 383.00,9.60"/>
        <lane id="merge_4" index="4" speed="30.00" length="276.00" width="3.20" shape="107.00,12.80 383.00,12.80"/>
        <lane id="merge_5" index="5" speed="30.00" length="276.00" width="3.20" shape="107.00,16.00 383.00,16.00"/>
    </edge>
    <edge id="ramp" from="ramp_start" to="merge_start" priority="-1" spreadType="center" shape="50.40,-11.20 95.00,0.00 107.00,0.00">
        <lane id="ramp_0" index="0" speed="30.00" length="57.98" width="3.20" shape="50.40,-11.20 95.00,0.00 107.00,0.00"/>
    </edge>
    <edge id="upstream" from="upstream_start" to="merge_start" priority="-1" spreadType="center" shape="0.00,9.60 107.00,9.60">
        <lane id="upstream_0" index="0" speed="30.00" length="107.00" width="3.20" shape="0.00,3.20 107.00,3.20"/>
        <lane id="upstream_1" index="1" speed="30.00" length="107.00" width="3.20" shape="0.00,6.40 107.00,6.40"/>
        <lane id="upstream_2" index="2" speed="30.00" length="107.00" width="3.20" shape="0.00,9.60 107.00,9.60"/>
        <lane id="upstream_3" index="3" speed="30.00" length="107.00" width="3.20" shape="0.00,12.80 107.00,12.80"/>
        <lane id="upstream_4" index="4" speed="30.00" length="107.00" width="3.20" shape="0.00,16.00 107.00,16.00"/>
    </edge>

    <junction id="merge_end" type="priority" x="383.00" y="8.00" incLanes="merge_0 merge_1 merge_2 merge_3 merge_4 merge_5" intLanes=":merge_end_0_0 :merge_end_0_1 :merge_end_0_2 :merge_end_0_3 :merge_end_0_4" shape="383.00,17.60 383.00,-1.60 383.00,17.60" radius="0.00">
        <request index="0" response="00000" foes="00000" cont="0"/>
        <request index="1" response="00000" foes="00000" cont="0"/>
        <request index="2" response="00000" foes="00000" cont="0"/>
        <request index="3" response="00000" foes="00000" cont="0"/>
        <request index="4" response="00000" foes="00000" cont="0"/>
    </junction>
    <junction id="merge_start" type="priority" x="107.00" y="8.00" incLanes="upstream_0 upstream_1 upstream_2 upstream_3 upstream_4 ramp_0" intLanes=":merge_start_0_0 :merge_start_0_1 :merge_start_0_2 :merge_start_0_3 :merge_start_0_4 :merge_start_5_0" shape="107.00,17.60 107.00,-1.60 107.00,17.60" radius="0.00">
        <request index="0" response="000000" foes="000000" cont="0"/>
        <request index="1" response="000000" foes="000000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="000000" cont="0"/>
        <request index="4" response="000000" foes="000000" cont="0"/>
        <request index="5" response="000000" foes="000000" cont="0"/>
    </junction>
    <junction id="ramp_start" type="dead_end" x="50.40" y="-11.20" incLanes="" intLanes="" shape="50.01,-9.65 50.79,-12.75"/>
    <junction id="road_end" type="dead_end" x="629.00" y="9.60" incLanes="downstream_0 downstream_1 downstream_2 downstream_3 downstream_4" intLanes="" shape="629.00,1.60 629.00,17.60"/>
    <junction id="upstream_start" type="dead_end" x="0.00" y="9.60" incLanes="" intLanes="" shape="0.00,17.60 0.00,1.60"/>

    <connection from="merge" to="downstream" fromLane="1" toLane="0" via=":merge_end_0_0" dir="s" state="M"/>
    <connection from="merge" to="downstream" fromLane="2" toLane="1" via=":merge_end_0_1" dir="s" state="M"/>
    <connection from="merge" to="downstream" fromLane="3" toLane="2" via=":merge_end_0_2" dir="s" state="M"/>
    <connection from="merge" to="downstream" fromLane="4" toLane="3" via=":merge_end_0_3" dir="s" state="M"/>
    <connection from="merge" to="downstream" fromLane="5" toLane="4" via=":merge_end_0_4" dir="s" state="M"/>
    <connection from="ramp" to="merge" fromLane="0" toLane="0" via=":merge_start_5_0" dir="s" state="M"/>
    <connection from="upstream" to="merge" fromLane="0" toLane="1" via=":merge_start_0_0" dir="s" state="M"/>
    <connection from="upstream" to="merge" fromLane="1" toLane="2" via=":merge_start_0_1" dir="s" state="M"/>
    <connection from="upstream" to="merge" fromLane="2" toLane="3" via=":merge_start_0_2" dir="s" state="M"/>
    <connection from="upstream" to="merge" fromLane="3" toLane="4" via=":merge_start_0_3" dir="s" state="M"/>
    <connection from="upstream" to="merge" fromLane="4" toLane="5" via=":merge_start_0_4" dir="s" state="M"/>

    <connection from=":merge_end_0" to="downstream" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":merge_end_0" to="downstream" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":merge_end_0" to="downstream" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":merge_end_0" to="downstream" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":merge_end_0" to="downstream" fromLane="4" toLane="4" dir="s" state="M"/>
    <connection from=":merge_start_0" to="merge" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":merge_start_0" to="merge" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":merge_start_0" to="merge" fromLane="2" toLane="3" dir="s" state="M"/>
    <connection from=":merge_start_0" to="merge" fromLane="3" toLane="4" dir="s" state="M"/>
    <connection from=":merge_start_0" to="merge" fromLane="4" toLane="5" dir="s" state="M"/>
    <connection from=":merge_start_5" to="merge" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
