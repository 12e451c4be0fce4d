<?xml version="1.0" encoding="UTF-8"?>
<!-- Road users and routes of the T-intersection, read by SUMO and by the Rust map alike.
     Sizes follow the paper's simulator: cars 4.0 x 1.8 m, pedestrians 1.0 x 1.0 m. -->
<routes>
    <vType id="ego" vClass="passenger" length="4.0" width="1.8" minGap="0" accel="2.0" decel="4.0" emergencyDecel="4.0" sigma="0" speedDev="0" maxSpeed="10.0" color="0,0.4,1"/>
    <vType id="car" vClass="passenger" length="4.0" width="1.8" minGap="1.0" accel="2.0" decel="4.5" emergencyDecel="9.0" sigma="0.5" speedDev="0" maxSpeed="10.0"/>
    <vType id="ped" vClass="pedestrian" length="1.0" width="1.0" maxSpeed="2.0" speedDev="0"/>

    <!-- The ego's left turn from the side road onto the westbound lane. -->
    <route id="ego" edges="S2C C2W"/>
    <!-- The four routes of the other cars (original-implementation.md §1.4). -->
    <route id="EW" edges="E2C C2W"/>
    <route id="ES" edges="E2C C2S"/>
    <route id="WE" edges="W2C C2E"/>
    <route id="WS" edges="W2C C2S"/>
</routes>
