<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <poly id="building_west" type="building" color="140,140,140" fill="1" layer="1" shape="-5.000,-5.000 -23.750,-5.000 -23.750,-9.500 -5.000,-9.500 -5.000,-5.000"/>
</additional>
