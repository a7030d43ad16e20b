"""apf-mav: Artificial Potential Field guidance for fixed-wing UAVs over MAVLink.

Frame convention inside the package: local NED (north, east, down) in metres,
angles in radians, SI units everywhere. The paper's x, y, z are north, east and
altitude (up); its psi is MAVLink's yaw (0 = north, positive clockwise seen from
above). Conversions to altitude and degrees live in :mod:`apf_mav.core.frames`, geodetic ones in
:mod:`apf_mav.core.geo`; they happen only at the edges (files, CSV, MAVLink).
"""

__version__ = "0.1.0"
