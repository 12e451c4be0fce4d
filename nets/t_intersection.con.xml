<?xml version="1.0" encoding="UTF-8"?>
<!-- Vehicle movements and zebra crossings (pedestrians have priority).
     visibility="50" keeps main-road cars from crawling to every zebra (see shared/reference/sumo-notes.md §5). -->
<connections>
    <connection from="W2C" to="C2E" fromLane="1" toLane="1" visibility="50"/>
    <connection from="W2C" to="C2S" fromLane="1" toLane="1" visibility="50"/>
    <connection from="E2C" to="C2W" fromLane="1" toLane="1" visibility="50"/>
    <connection from="E2C" to="C2S" fromLane="1" toLane="1" visibility="50"/>
    <connection from="S2C" to="C2W" fromLane="1" toLane="1"/>
    <connection from="S2C" to="C2E" fromLane="1" toLane="1"/>
    <crossing node="C" edges="C2E E2C" priority="true"/>
    <crossing node="C" edges="C2S S2C" priority="true"/>
    <crossing node="C" edges="C2W W2C" priority="true"/>
</connections>
