"""The fence store, as ArduPlane keeps it: items of mission type FENCE, checked item by item and as a whole.

From ArduPilot's ``libraries/GCS_MAVLink/MissionItemProtocol_Fence.cpp`` (commit 90700977c5):

* each item on arrival (``convert_MISSION_ITEM_INT_to_AC_PolyFenceItem``): a global frame (0, 3, 5, 6, 10,
  11) or MAV_MISSION_UNSUPPORTED_FRAME; one of MAV_CMD_NAV_FENCE_* (5000..5004) or MAV_MISSION_UNSUPPORTED;
  a polygon vertex's count (param 1) at most 255 or MAV_MISSION_INVALID_PARAM1;
* the whole fence at the end (``AC_PolyFence_loader::validate_fence``): polygons of at least 3 vertices
  whose items agree on type and count, no circle or return point inside a polygon, positive circle radii,
  at most one return point, valid latitudes and longitudes; else MAV_MISSION_ERROR and ArduPlane's
  warning text;
* it keeps only the type, the position, the radius or vertex count (``AC_PolyFenceItem``) and sends
  the rest back as 0, frame 0.

One difference, apf-mav's own: an item with a shape code in param 3 (apf-mav's extension for solid
obstacles, :mod:`apf_mav.formats.fences`) is kept and served back as uploaded.
"""

from __future__ import annotations

from apf_mav.mavlink.messages import GLOBAL_FRAMES
from apf_mav.mavlink.messages import MissionItemInt as Item

from .transport import M

RETURN_POINT, POLY_INCLUSION, POLY_EXCLUSION = (M.MAV_CMD_NAV_FENCE_RETURN_POINT,
                                                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)  # fmt: skip
CIRCLE_INCLUSION, CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
FENCE_COMMANDS = frozenset({RETURN_POINT, POLY_INCLUSION, POLY_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION})


def check_item(it: Item) -> int:
    """0 if ArduPlane takes the item on arrival, else the MAV_MISSION_RESULT it answers."""
    if it.frame not in GLOBAL_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    if it.command not in FENCE_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED
    if it.command in (POLY_INCLUSION, POLY_EXCLUSION) and it.param1 > 255:
        return M.MAV_MISSION_INVALID_PARAM1
    return 0


def validate_fence(items: list[Item]) -> str | None:
    """None for a fence ArduPlane stores, else its warning text."""
    expecting, left, count = 0, 0, 0
    seen_return = False
    for it in items:
        cmd = it.command
        if cmd in (POLY_INCLUSION, POLY_EXCLUSION):
            n = int(it.param1)
            if n < 3:
                return f"Invalid vertex count ({n})"
            if left == 0:
                expecting, left, count = cmd, n, n
            elif cmd != expecting:
                return f"Received incorrect vertex type (want={expecting} got={cmd})"
            elif n != count:
                return f"Unexpected vertex count want={count} got={n}"
            left -= 1
        elif cmd in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT):
            if left:
                return f"Received incorrect type (want={expecting} got={cmd})"
            if cmd != RETURN_POINT and not it.param1 > 0:
                return "Non-positive circle radius"
            if cmd == RETURN_POINT:
                if seen_return:
                    return "Multiple return points"
                seen_return = True
        if not (abs(it.x) <= 900_000_000 and abs(it.y) <= 1_800_000_000):
            return "Bad lat or lon"
    if left:
        return "Incorrect item count"
    return None


def stored(it: Item) -> Item:
    """The item as ArduPlane keeps and serves it (see the module docs); apf-mav's shapes as uploaded."""
    if it.param3 != 0.0 and it.command in (POLY_EXCLUSION, CIRCLE_EXCLUSION):
        return it._replace(current=0, autocontinue=0)
    p1 = it.param1 if it.command != RETURN_POINT else 0.0
    return it._replace(frame=0, current=0, autocontinue=0, param1=p1, param2=0.0, param3=0.0, param4=0.0, z=0.0)
