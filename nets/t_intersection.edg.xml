<?xml version="1.0" encoding="UTF-8"?>
<!-- One 3 m lane per direction plus a 2 m sidewalk (lane index 0; the car lane is index 1).
     Main road (priority 3) has right of way over the side road (priority 1). Speed limit 10 m/s. -->
<edges>
    <edge id="W2C" from="W" to="C" priority="3" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
    <edge id="C2W" from="C" to="W" priority="3" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
    <edge id="E2C" from="E" to="C" priority="3" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
    <edge id="C2E" from="C" to="E" priority="3" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
    <edge id="S2C" from="S" to="C" priority="1" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
    <edge id="C2S" from="C" to="S" priority="1" numLanes="1" speed="10.0" width="3.0" sidewalkWidth="2.0"/>
</edges>
