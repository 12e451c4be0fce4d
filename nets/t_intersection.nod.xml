<?xml version="1.0" encoding="UTF-8"?>
<!-- T-intersection of Bouton et al. (IV 2019): main road east-west, side road from the south.
     The junction centre is the origin; arms are 50 m so that traffic enters the 30 m window at speed. -->
<nodes>
    <node id="C" x="0" y="0" type="priority"/>
    <node id="W" x="-50" y="0" type="priority"/>
    <node id="E" x="50" y="0" type="priority"/>
    <node id="S" x="0" y="-50" type="priority"/>
</nodes>
