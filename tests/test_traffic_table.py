"""ADSB_VEHICLE and a fleet's GLOBAL_POSITION_INT, through real pymavlink encoding, become tracks (issue 14)."""

from __future__ import annotations

import math

import pytest

from apf_mav.core.geo import GeoOrigin, geodetic_to_ned
from apf_mav.drivers.traffic_table import TrafficTable
from apf_mav.mavlink import messages as mm
from apf_mav.mavlink.dialect import ARDUPILOTMEGA

ml = ARDUPILOTMEGA.module
HOME = GeoOrigin(-35.363261, 149.165230, 584.0)
VALID = (ml.ADSB_FLAGS_VALID_COORDS | ml.ADSB_FLAGS_VALID_ALTITUDE | ml.ADSB_FLAGS_VALID_HEADING
         | ml.ADSB_FLAGS_VALID_VELOCITY | ml.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)  # fmt: skip


def wire(msg, srcsys: int = 1) -> mm.Record:  # type: ignore[no-untyped-def]
    """The record the edge makes of ``msg``, packed and parsed by pymavlink."""
    enc = ml.MAVLink(None, srcSystem=srcsys, srcComponent=1)
    dec = ml.MAVLink(None)
    (out,) = dec.parse_buffer(msg.pack(enc))
    return mm.decode(out)


def adsb(flags: int = VALID, lat: float = -35.3620, lon: float = 149.1660, alt_m: float = 684.0, heading_deg=270.0,
         speed=40.0, climb=-2.0, tslc: int = 1, icao: int = 0x7C1234):  # type: ignore[no-untyped-def]  # fmt: skip
    return ml.MAVLink_adsb_vehicle_message(icao, round(lat * 1e7), round(lon * 1e7), 0, round(alt_m * 1000),
                                           round(heading_deg * 100), round(speed * 100), round(climb * 100),
                                           b"QFA123", 0, tslc, flags, 1200)  # fmt: skip


def test_an_adsb_target_becomes_a_track_in_the_ownships_frame() -> None:
    table = TrafficTable(HOME, own_sysid=1)
    table.update(wire(adsb()), now_s=100.0)
    (tr,) = table.tracks()
    n, e, d = geodetic_to_ned(-35.3620, 149.1660, 684.0, HOME)
    assert tr.ident == "icao-7C1234" and tr.t_s == 99.0  # reported 1 s after the receiver heard it
    assert (tr.north_m, tr.east_m, tr.down_m) == pytest.approx((n, e, d), abs=0.02)
    assert (tr.vn_mps, tr.ve_mps, tr.vd_mps) == pytest.approx((0.0, -40.0, 2.0), abs=1e-6)  # west, descending
    assert tr.radius_m == 15.0
    table.update(wire(adsb(lat=-35.3621)), now_s=101.0)  # the newest report replaces the last
    assert len(table.tracks()) == 1 and table.tracks()[0].t_s == 100.0


def test_the_validity_flags_are_honoured() -> None:
    table = TrafficTable(HOME, own_sysid=1)
    table.update(wire(adsb(flags=ml.ADSB_FLAGS_VALID_COORDS)), 10.0)  # no altitude: no position to keep clear of
    assert table.tracks() == []
    table.update(wire(adsb(flags=ml.ADSB_FLAGS_VALID_COORDS | ml.ADSB_FLAGS_VALID_ALTITUDE)), 10.0)
    (tr,) = table.tracks()
    assert (tr.vn_mps, tr.ve_mps, tr.vd_mps) == (0.0, 0.0, 0.0)  # velocity not valid: taken as standing still


def test_impossible_reports_are_counted_and_dropped_never_raised() -> None:
    table = TrafficTable(HOME, own_sysid=1)
    table.update(wire(adsb(speed=400.0)), 10.0)  # faster than an aircraft
    table.update(wire(adsb(lat=10.0, lon=10.0)), 10.0)  # thousands of km away: a wrong report
    table.update(wire(adsb(lat=95.0)), 10.0)  # no such latitude
    assert table.tracks() == [] and table.refused == 3


def test_in_a_fleet_the_other_vehicles_are_tracks_and_the_own_is_not() -> None:
    gpi = ml.MAVLink_global_position_int_message(5000, round(-35.3625 * 1e7), round(149.1650 * 1e7), 634_000, 50_000,
                                                 1500, -500, 0, 9000)  # fmt: skip
    fleet = TrafficTable(HOME, own_sysid=1, fleet=True)
    fleet.update(wire(gpi, srcsys=1), 20.0)  # our own vehicle
    fleet.update(wire(gpi, srcsys=2), 20.0)
    (tr,) = fleet.tracks()
    assert tr.ident == "sys2" and (tr.vn_mps, tr.ve_mps) == pytest.approx((15.0, -5.0))
    alone = TrafficTable(HOME, own_sysid=1)  # not a fleet: the others' positions are not traffic
    alone.update(wire(gpi, srcsys=2), 20.0)
    assert alone.tracks() == []
    assert math.isfinite(tr.north_m)
