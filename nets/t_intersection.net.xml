<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14T14:52:31.673487+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="t_intersection.nod.xml"/>
        <edge-files value="t_intersection.edg.xml"/>
        <connection-files value="t_intersection.con.xml"/>
    </input>

    <output>
        <output-file value="t_intersection.net.xml"/>
        <output.street-names value="false"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <building_defaults>
        <default.crossing-width value="3.0"/>
    </building_defaults>

    <junctions>
        <no-turnarounds value="true"/>
        <junctions.corner-detail value="5"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-50.00,-50.00,50.00,0.00" origBoundary="-50.00,-50.00,50.00,0.00" projParameter="!"/>

    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" disallow="pedestrian" speed="10.00" length="14.00" width="3.00" shape="7.00,1.50 -7.00,1.50"/>
    </edge>
    <edge id=":C_1" function="internal">
        <lane id=":C_1_0" index="0" disallow="pedestrian" speed="7.86" length="13.71" width="3.00" shape="7.00,1.50 3.28,0.97 0.63,-0.63 -0.97,-3.28 -1.50,-7.00"/>
    </edge>
    <edge id=":C_2" function="internal">
        <lane id=":C_2_0" index="0" disallow="pedestrian" speed="6.43" length="8.87" width="3.00" shape="1.50,-7.00 1.84,-4.59 2.88,-2.88 4.59,-1.84 7.00,-1.50"/>
    </edge>
    <edge id=":C_3" function="internal">
        <lane id=":C_3_0" index="0" disallow="pedestrian" speed="7.86" length="13.71" width="3.00" shape="1.50,-7.00 0.97,-3.28 -0.63,-0.63 -3.28,0.97 -7.00,1.50"/>
    </edge>
    <edge id=":C_4" function="internal">
        <lane id=":C_4_0" index="0" disallow="pedestrian" speed="6.43" length="8.87" width="3.00" shape="-7.00,-1.50 -4.59,-1.84 -2.88,-2.88 -1.84,-4.59 -1.50,-7.00"/>
    </edge>
    <edge id=":C_5" function="internal">
        <lane id=":C_5_0" index="0" disallow="pedestrian" speed="10.00" length="14.00" width="3.00" shape="-7.00,-1.50 7.00,-1.50"/>
    </edge>
    <edge id=":C_c0" function="crossing" crossingEdges="C2E E2C">
        <lane id=":C_c0_0" index="0" allow="pedestrian" speed="2.78" length="6.00" width="3.00" shape="5.50,-3.00 5.50,3.00" outlineShape="7.00,-3.00 7.00,3.00 4.00,3.00 4.00,-4.00 4.78,-3.44 5.78,-3.11"/>
    </edge>
    <edge id=":C_c1" function="crossing" crossingEdges="C2S S2C">
        <lane id=":C_c1_0" index="0" allow="pedestrian" speed="2.78" length="6.00" width="3.00" shape="-3.00,-5.50 3.00,-5.50" outlineShape="-3.00,-7.00 3.00,-7.00 3.11,-5.78 3.44,-4.78 4.00,-4.00 -4.00,-4.00 -3.44,-4.78 -3.11,-5.78"/>
    </edge>
    <edge id=":C_c2" function="crossing" crossingEdges="C2W W2C">
        <lane id=":C_c2_0" index="0" allow="pedestrian" speed="2.78" length="6.00" width="3.00" shape="-5.50,3.00 -5.50,-3.00" outlineShape="-7.00,3.00 -7.00,-3.00 -5.78,-3.11 -4.78,-3.44 -4.00,-4.00 -4.00,3.00"/>
    </edge>
    <edge id=":C_w0" function="walkingarea">
        <lane id=":C_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.95" width="3.00" shape="-4.00,3.00 -7.00,3.00 -7.00,5.00 7.00,5.00 7.00,3.00 4.00,3.00"/>
    </edge>
    <edge id=":C_w1" function="walkingarea">
        <lane id=":C_w1_0" index="0" allow="pedestrian" speed="2.78" length="3.32" width="3.00" shape="7.00,-3.00 7.00,-5.00 5.00,-7.00 3.00,-7.00 3.11,-5.78 3.44,-4.78 4.00,-4.00 4.78,-3.44 5.78,-3.11"/>
    </edge>
    <edge id=":C_w2" function="walkingarea">
        <lane id=":C_w2_0" index="0" allow="pedestrian" speed="2.78" length="3.32" width="3.00" shape="-3.00,-7.00 -5.00,-7.00 -7.00,-5.00 -7.00,-3.00 -5.78,-3.11 -4.78,-3.44 -4.00,-4.00 -3.44,-4.78 -3.11,-5.78"/>
    </edge>
    <edge id=":E_w0" function="walkingarea">
        <lane id=":E_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.00" width="2.00" shape="50.00,3.00 50.00,5.00 50.00,-5.00 50.00,-3.00"/>
    </edge>
    <edge id=":S_w0" function="walkingarea">
        <lane id=":S_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.00" width="2.00" shape="3.00,-50.00 5.00,-50.00 -5.00,-50.00 -3.00,-50.00"/>
    </edge>
    <edge id=":W_w0" function="walkingarea">
        <lane id=":W_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.00" width="2.00" shape="-50.00,-3.00 -50.00,-5.00 -50.00,5.00 -50.00,3.00"/>
    </edge>

    <edge id="C2E" from="C" to="E" priority="3">
        <lane id="C2E_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="7.00,-4.00 50.00,-4.00"/>
        <lane id="C2E_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="7.00,-1.50 50.00,-1.50"/>
    </edge>
    <edge id="C2S" from="C" to="S" priority="1">
        <lane id="C2S_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="-4.00,-7.00 -4.00,-50.00"/>
        <lane id="C2S_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="-1.50,-7.00 -1.50,-50.00"/>
    </edge>
    <edge id="C2W" from="C" to="W" priority="3">
        <lane id="C2W_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="-7.00,4.00 -50.00,4.00"/>
        <lane id="C2W_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="-7.00,1.50 -50.00,1.50"/>
    </edge>
    <edge id="E2C" from="E" to="C" priority="3">
        <lane id="E2C_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="50.00,4.00 7.00,4.00"/>
        <lane id="E2C_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="50.00,1.50 7.00,1.50"/>
    </edge>
    <edge id="S2C" from="S" to="C" priority="1">
        <lane id="S2C_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="4.00,-50.00 4.00,-7.00"/>
        <lane id="S2C_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="1.50,-50.00 1.50,-7.00"/>
    </edge>
    <edge id="W2C" from="W" to="C" priority="3">
        <lane id="W2C_0" index="0" allow="pedestrian" speed="10.00" length="43.00" width="2.00" shape="-50.00,-4.00 -7.00,-4.00"/>
        <lane id="W2C_1" index="1" disallow="pedestrian" speed="10.00" length="43.00" width="3.00" shape="-50.00,-1.50 -7.00,-1.50"/>
    </edge>

    <junction id="C" type="priority" x="0.00" y="0.00" incLanes="E2C_0 E2C_1 S2C_0 S2C_1 W2C_0 W2C_1 :C_w1_0 :C_w2_0 :C_w0_0" intLanes=":C_0_0 :C_1_0 :C_2_0 :C_3_0 :C_4_0 :C_5_0 :C_c0_0 :C_c1_0 :C_c2_0" shape="7.00,5.00 7.00,-5.00 5.89,-5.22 5.50,-5.50 5.22,-5.89 5.06,-6.39 5.00,-7.00 -5.00,-7.00 -5.22,-5.89 -5.50,-5.50 -5.89,-5.22 -6.39,-5.06 -7.00,-5.00 -7.00,5.00">
        <request index="0" response="101000000" foes="101001000" cont="0"/>
        <request index="1" response="011110000" foes="011111000" cont="0"/>
        <request index="2" response="011100000" foes="011100000" cont="0"/>
        <request index="3" response="110100011" foes="110100011" cont="0"/>
        <request index="4" response="110000000" foes="110000010" cont="0"/>
        <request index="5" response="101000000" foes="101001110" cont="0"/>
        <request index="6" response="000000000" foes="000100111" cont="0"/>
        <request index="7" response="000000000" foes="000011110" cont="0"/>
        <request index="8" response="000000000" foes="000111001" cont="0"/>
    </junction>
    <junction id="E" type="dead_end" x="50.00" y="0.00" incLanes="C2E_0 C2E_1" intLanes="" shape="50.00,0.00 50.00,-5.00 50.00,0.00"/>
    <junction id="S" type="dead_end" x="0.00" y="-50.00" incLanes="C2S_0 C2S_1" intLanes="" shape="0.00,-50.00 -5.00,-50.00 0.00,-50.00"/>
    <junction id="W" type="dead_end" x="-50.00" y="0.00" incLanes="C2W_0 C2W_1" intLanes="" shape="-50.00,0.00 -50.00,5.00 -50.00,0.00"/>

    <connection from="E2C" to="C2W" fromLane="1" toLane="1" via=":C_0_0" dir="s" state="m" visibility="50.00"/>
    <connection from="E2C" to="C2S" fromLane="1" toLane="1" via=":C_1_0" dir="l" state="m" visibility="50.00"/>
    <connection from="S2C" to="C2E" fromLane="1" toLane="1" via=":C_2_0" dir="r" state="m"/>
    <connection from="S2C" to="C2W" fromLane="1" toLane="1" via=":C_3_0" dir="l" state="m"/>
    <connection from="W2C" to="C2S" fromLane="1" toLane="1" via=":C_4_0" dir="r" state="m" visibility="50.00"/>
    <connection from="W2C" to="C2E" fromLane="1" toLane="1" via=":C_5_0" dir="s" state="m" visibility="50.00"/>

    <connection from=":C_0" to="C2W" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_1" to="C2S" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":C_2" to="C2E" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_3" to="C2W" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":C_4" to="C2S" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_5" to="C2E" fromLane="0" toLane="1" dir="s" state="M"/>

    <connection from=":C_c0" to=":C_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_c1" to=":C_w1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_c2" to=":C_w2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w0" to=":C_c2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w0" to="C2W" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="E2C" to=":C_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w1" to=":C_c0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w1" to="C2E" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="S2C" to=":C_w1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w2" to=":C_c1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w2" to="C2S" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="W2C" to=":C_w2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":E_w0" to="E2C" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="C2E" to=":E_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":S_w0" to="S2C" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="C2S" to=":S_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":W_w0" to="W2C" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="C2W" to=":W_w0" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
