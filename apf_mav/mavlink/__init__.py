"""The MAVLink edge: the one place that speaks MAVLink (pymavlink) to the rest of apf-mav."""
