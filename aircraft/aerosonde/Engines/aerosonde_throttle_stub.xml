<?xml version="1.0"?>
<!-- Zero-power engine: it makes JSBSim create the throttle channel that trim drives.
     The Aerosonde's thrust is the FCS function fcs/thrust-lbs applied as an external force. -->
<electric_engine name="aerosonde_throttle_stub">
  <power unit="WATTS"> 0 </power>
</electric_engine>
