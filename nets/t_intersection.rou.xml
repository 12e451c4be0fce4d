<?xml version="1.0" encoding="UTF-8"?>
<!-- Road users and routes of the T-intersection, read by SUMO and by the Rust map alike.
     Sizes follow the paper's simulator: cars 4.0 x 1.8 m, pedestrians 1.0 x 1.0 m.
     Cars drive SUMO's IDM with the mirror's parameters (src/params.rs: a_max 1, b 2, d_max 9,
     T 1.5 s, s0 1 m, delta 4, v0 6 m/s everywhere, turns included; sumo-behaviour-notes §1).
     IDM ignores sigma; the paper's acceleration noise is added by the SUMO world (src/world/sumo). -->
<routes>
    <vType id="ego" vClass="passenger" length="4.0" width="1.8" minGap="0" accel="2.0" decel="4.0" emergencyDecel="4.0" sigma="0" speedDev="0" maxSpeed="10.0" color="0,0.4,1"/>
    <vType id="car" vClass="passenger" length="4.0" width="1.8" carFollowModel="IDM" accel="1.0" decel="2.0" emergencyDecel="9.0" tau="1.5" minGap="1.0" delta="4" stepping="0.1" sigma="0" speedDev="0" maxSpeed="6.0"/>
    <vType id="ped" vClass="pedestrian" length="1.0" width="1.0" maxSpeed="2.0" speedDev="0"/>

    <!-- The ego's left turn from the side road onto the westbound lane. -->
    <route id="ego" edges="S2C C2W"/>
    <!-- The four routes of the other cars (original-implementation.md §1.4). -->
    <route id="EW" edges="E2C C2W"/>
    <route id="ES" edges="E2C C2S"/>
    <route id="WE" edges="W2C C2E"/>
    <route id="WS" edges="W2C C2S"/>
</routes>
