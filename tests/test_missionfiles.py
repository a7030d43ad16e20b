"""Mission and obstacle files: real files (fixtures and broken copies of them), real pymavlink packets."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from apf_mav.core.geo import GeoOrigin, e7_from_deg
from apf_mav.errors import InputError
from apf_mav.formats.mission_files import load_mission, read_mission, read_plan, read_waypoints
from apf_mav.formats.missions import GeoMission, LocalMission, MissionItem, geo_mission_from_items, mission_from_items
from apf_mav.formats.obstacles import read_obstacles
from apf_mav.formats.scenario import load_scenario

FIXTURES = Path(__file__).parent / "fixtures" / "missions"
PLAN = FIXTURES / "figure8.plan"
WPL = FIXTURES / "figure8.waypoints"
HOME = GeoOrigin(-35.363261, 149.165230, 584.0)
# The paper's figure eight (scenario paper-figure8), placed about HOME at relative altitudes 5 and 20 m.
PAPER_NED = ((60.0, 60.0, -5.0), (60.0, -60.0, -5.0), (-60.0, 60.0, -20.0), (-60.0, -60.0, -20.0))
SCENARIO_DIR = Path(__file__).parent.parent / "apf_mav" / "scenarios"


def _close(a: tuple[tuple[float, float, float], ...], b: tuple[tuple[float, float, float], ...], tol_m: float) -> bool:
    return len(a) == len(b) and all(math.dist(p, q) <= tol_m for p, q in zip(a, b, strict=True))


# ------------------------------------------------------------------------------------- missions


def test_plan_and_waypoints_of_the_same_mission_agree() -> None:
    plan = read_mission(PLAN)
    wpl = read_mission(WPL)
    assert isinstance(plan, GeoMission) and isinstance(wpl, GeoMission)
    assert plan.home == wpl.home == HOME
    a, b = plan.to_mission().waypoints_ned, wpl.to_mission().waypoints_ned
    assert _close(a, b, 0.01)
    assert _close(a, PAPER_NED, 0.01)  # 7-decimal degrees: about 5 mm


def test_notes_count_what_is_not_flown() -> None:
    for path in (PLAN, WPL):
        geo = read_mission(path)
        notes = geo.notes
        assert any("NAV_TAKEOFF is the autopilot's; the guidance is engaged above 20 m" in n for n in notes)
        assert any("DO_CHANGE_SPEED to 15 m/s airspeed from the next waypoint on" in n for n in notes)
        m = geo.to_mission(HOME)
        assert m.speeds_mps == (None, 15.0, 15.0, 15.0) and m.takeoff_down_m == pytest.approx(-20.0)


def test_relative_and_amsl_altitudes_about_an_origin_below_home() -> None:
    # EKF origin 4 m below home and 100 m north of it: relative alt 5 -> down = -(5 + 584 - 580).
    origin = GeoOrigin(HOME.lat_deg + 100.0 / 110_957.4, HOME.lon_deg, 580.0)
    wps = read_plan(PLAN).to_mission(origin).waypoints_ned
    assert wps[0][2] == pytest.approx(-9.0)  # frame 3, alt 5
    assert wps[2][2] == pytest.approx(-24.0)  # frame 0, alt 604 AMSL
    assert wps[3][2] == pytest.approx(-24.0)  # frame 3, alt 20
    assert wps[0][0] == pytest.approx(60.0 - 100.0, abs=0.01)


def test_acceptance_radius_is_passed_on() -> None:
    assert load_mission(PLAN, HOME, acceptance_radius_m=12.0).acceptance_radius_m == 12.0
    assert load_mission(PLAN).acceptance_radius_m == 5.0


def _waypoints_items() -> list[tuple[int, int, int, int, int, float]]:
    items = []
    for line in WPL.read_text().splitlines()[1:]:
        c = line.split("\t")
        lat_e7, lon_e7 = e7_from_deg(float(c[8])), e7_from_deg(float(c[9]))
        items.append((int(c[0]), int(c[2]), int(c[3]), lat_e7, lon_e7, float(c[10])))
    return items


def test_items_from_the_vehicle_take_the_same_path() -> None:
    # ArduPilot: seq 0 is home.
    from_items = mission_from_items(_waypoints_items(), HOME, first_is_home=True)
    assert from_items.waypoints_ned == read_waypoints(WPL).to_mission(HOME).waypoints_ned
    # PX4: home is not in the mission; it comes from HOME_POSITION.
    px4 = mission_from_items(_waypoints_items()[1:], None, home=HOME)
    assert px4.waypoints_ned == from_items.waypoints_ned


def test_items_as_real_mavlink_packets() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    decoded = []
    for seq, frame, command, x, y, z in _waypoints_items():
        msg = mavlink2.MAVLink_mission_item_int_message(255, 190, seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, z, 0)
        decoded.append(mav.decode(bytearray(msg.pack(mav))))
    mission = mission_from_items(decoded, HOME, first_is_home=True)
    assert _close(mission.waypoints_ned, PAPER_NED, 0.01)


def test_loiter_and_spline_become_waypoints_and_takeoff_is_the_autopilots() -> None:
    lat, lon = e7_from_deg(-35.3627203), e7_from_deg(149.1658901)
    items = [
        MissionItem(0, 3, 22, lat, lon, 30.0),  # takeoff (with a position: still the autopilot's)
        MissionItem(1, 3, 82, lat, lon, 40.0),  # spline waypoint
        MissionItem(2, 3, 17, lat, lon, 50.0),  # loiter unlimited, not the last NAV item: flown through
        MissionItem(3, 2, 177, 0, 0, 0.0),  # DO_JUMP
        MissionItem(4, 3, 21, 0, 0, 0.0),  # land
    ]
    geo = geo_mission_from_items(items, home=HOME)
    assert [w.alt_amsl_m for w in geo.waypoints] == [624.0, 634.0]
    assert geo.takeoff_alt_amsl_m == 614.0 and geo.end_mode is None
    text = " | ".join(geo.notes)
    assert "NAV_LOITER_UNLIM is flown through" in text and "DO_JUMP ignored" in text
    assert "1 x DO_JUMP" in text and "1 x NAV_LAND" in text and "NAV_TAKEOFF is the autopilot's" in text


def test_scenario_toml_is_a_local_mission() -> None:
    path = SCENARIO_DIR / "paper-figure8.toml"
    local = read_mission(path)
    assert isinstance(local, LocalMission)
    assert local.to_mission(HOME) == load_scenario(path).mission
    assert local.to_mission().waypoints_ned == PAPER_NED


# ------------------------------------------------------------------------------ bad mission input


def _plan_data() -> dict[str, Any]:
    return json.loads(PLAN.read_text())


def _write_plan(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(data))  # json.dumps writes NaN as the literal NaN, which json.loads reads
    return path


def _write_wpl(tmp_path: Path, edit: Any) -> Path:
    lines = WPL.read_text().splitlines()
    edit(lines)
    path = tmp_path / "bad.waypoints"
    path.write_text("\n".join(lines) + "\n")
    return path


def _one_line_error(func: Any, *args: Any, **kwargs: Any) -> str:
    with pytest.raises(InputError) as exc:
        func(*args, **kwargs)
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_missing_file(tmp_path: Path) -> None:
    for name in ("none.plan", "none.waypoints", "none.toml"):
        assert _one_line_error(load_mission, tmp_path / name, HOME).endswith(f"{name}: no such file")


def test_malformed_json(tmp_path: Path) -> None:
    path = tmp_path / "broken.plan"
    path.write_text('{"fileType": "Plan", "mission": {')
    assert "broken.plan: malformed JSON: " in _one_line_error(read_plan, path)


def test_wrong_file_type(tmp_path: Path) -> None:
    data = _plan_data()
    data["fileType"] = "GeoFence"
    assert "bad.plan: fileType: must be 'Plan'" in _one_line_error(read_plan, _write_plan(tmp_path, data))


def test_plan_waypoint_at_zero_zero(tmp_path: Path) -> None:
    data = _plan_data()
    data["mission"]["items"][3]["params"][4:6] = [0, 0]
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "bad.plan: mission.items[3] lat/lon: NAV_WAYPOINT at 0, 0" in text


def test_waypoints_waypoint_at_zero_zero(tmp_path: Path) -> None:
    def edit(lines: list[str]) -> None:
        c = lines[3].split("\t")
        c[8], c[9] = "0.0", "0.0"
        lines[3] = "\t".join(c)

    text = _one_line_error(read_waypoints, _write_wpl(tmp_path, edit))
    assert "bad.waypoints:4 lat/lon: NAV_WAYPOINT at 0, 0" in text


def test_empty_missions(tmp_path: Path) -> None:
    data = _plan_data()
    data["mission"]["items"] = []
    assert "mission.items: the mission is empty" in _one_line_error(read_plan, _write_plan(tmp_path, data))
    data = _plan_data()
    data["mission"]["items"] = [data["mission"]["items"][0], data["mission"]["items"][2]]  # takeoff, speed
    assert "bad.plan: the mission has no waypoints" in _one_line_error(read_plan, _write_plan(tmp_path, data))
    only_home = _write_wpl(tmp_path, lambda lines: lines.__delitem__(slice(2, None)))
    assert "bad.waypoints: the mission has no waypoints" in _one_line_error(read_waypoints, only_home)
    header_only = _write_wpl(tmp_path, lambda lines: lines.__delitem__(slice(1, None)))
    assert "no items after the header" in _one_line_error(read_waypoints, header_only)
    assert "the mission is empty" in _one_line_error(mission_from_items, [], HOME, first_is_home=True)


def test_nan_positions_and_altitudes(tmp_path: Path) -> None:
    data = _plan_data()
    data["mission"]["items"][1]["params"][4] = math.nan
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "mission.items[1].params[4]: (lat) must be a finite number, got nan" in text
    data = _plan_data()
    data["mission"]["items"][1]["params"][6] = math.nan
    assert "mission.items[1] alt: must be a finite number" in _one_line_error(read_plan, _write_plan(tmp_path, data))

    def edit(lines: list[str]) -> None:
        lines[3] = lines[3].replace("\t5.000000\t", "\tnan\t")

    assert "bad.waypoints:4 alt: must be a finite number" in _one_line_error(read_waypoints, _write_wpl(tmp_path, edit))


def test_unknown_and_terrain_frames(tmp_path: Path) -> None:
    data = _plan_data()
    data["mission"]["items"][1]["frame"] = 7
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "mission.items[1] frame: unknown frame 7 for NAV_WAYPOINT" in text
    data["mission"]["items"][1]["frame"] = 10
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "mission.items[1] frame: terrain-relative altitude (frame 10) needs terrain data" in text

    def edit(lines: list[str]) -> None:
        lines[6] = lines[6].replace("\t0\t16\t", "\t11\t16\t", 1)

    assert "bad.waypoints:7 frame: terrain-relative" in _one_line_error(read_waypoints, _write_wpl(tmp_path, edit))


def test_wrong_column_count_names_the_line(tmp_path: Path) -> None:
    def edit(lines: list[str]) -> None:
        lines[4] = lines[4].rsplit("\t", 1)[0]

    text = _one_line_error(read_waypoints, _write_wpl(tmp_path, edit))
    assert "bad.waypoints:5: expected 12 columns" in text and "got 11" in text


def test_bad_waypoints_header_and_number(tmp_path: Path) -> None:
    def header(lines: list[str]) -> None:
        lines[0] = "QGC WPL 120"

    assert "bad.waypoints:1: expected the header 'QGC WPL 110'" in _one_line_error(
        read_waypoints, _write_wpl(tmp_path, header)
    )

    def number(lines: list[str]) -> None:
        lines[3] = lines[3].replace("-35.36272030", "-35.36.272030")

    assert "bad.waypoints:4 lat: must be a number, got '-35.36.272030'" in _one_line_error(
        read_waypoints, _write_wpl(tmp_path, number)
    )

    def order(lines: list[str]) -> None:
        lines[3] = "9" + lines[3][1:]

    text = _one_line_error(read_waypoints, _write_wpl(tmp_path, order))
    assert "bad.waypoints:4 seq: out of order: 9 after 1" in text


def test_complex_item_is_refused(tmp_path: Path) -> None:
    data = _plan_data()
    data["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "survey", "version": 5})
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "mission.items[6].type: ComplexItem (survey) is not supported" in text


def test_relative_altitude_without_home(tmp_path: Path) -> None:
    data = _plan_data()
    del data["mission"]["plannedHomePosition"]
    text = _one_line_error(read_plan, _write_plan(tmp_path, data))
    assert "mission.items[0] frame: altitude relative to home (frame 3) but" in text and "has no home" in text


def test_no_home_and_no_origin(tmp_path: Path) -> None:
    data = _plan_data()
    del data["mission"]["plannedHomePosition"]
    for item in data["mission"]["items"]:
        item["frame"] = 0 if item["command"] in (16, 22) else item["frame"]  # waypoints and take-off AMSL
    geo = read_plan(_write_plan(tmp_path, data))
    assert geo.home is None
    assert "bad.plan: no home position to use as the local origin" in _one_line_error(geo.to_mission)
    assert geo.to_mission(HOME).waypoints_ned[0][2] == pytest.approx(584.0 - 5.0)  # alt 5 read as AMSL


def test_vehicle_items_must_be_integer_degE7() -> None:
    text = _one_line_error(mission_from_items, [(0, 0, 16, -35.3627203, 149.1658901, 600.0)], HOME)
    assert text.startswith("vehicle mission seq 0 x: must be an integer (degE7")


def test_far_away_origin_is_refused() -> None:
    sydney = GeoOrigin(-33.8688, 151.2093, 0.0)
    text = _one_line_error(read_plan(PLAN).to_mission, sydney)
    assert "mission.items[1]: is 251 km from the origin (-33.868800, 151.209300); more than 100 km" in text


# ------------------------------------------------------------------------------------ obstacles


def test_obstacles_from_toml_geodetic_toml_and_geojson_agree() -> None:
    local = read_obstacles(FIXTURES / "obstacles-local.toml")
    geo = read_obstacles(FIXTURES / "obstacles-geo.toml", HOME)
    geojson = read_obstacles(FIXTURES / "obstacles.geojson", HOME)
    assert geo == geojson
    assert [(o.shape, o.name, o.radius_m, o.height_m) for o in local] == [
        (o.shape, o.name, o.radius_m, o.height_m) for o in geo
    ]
    for a, b in zip(local, geo, strict=True):
        assert math.dist((a.north_m, a.east_m, a.down_m), (b.north_m, b.east_m, b.down_m)) < 1e-3
    assert local[0].down_m == -25.0 and local[2].height_m == 35.0  # sphere centre 25 m up, mast 35 m tall


def test_obstacle_altitudes_relative_to_home_and_amsl() -> None:
    origin = GeoOrigin(HOME.lat_deg, HOME.lon_deg, 580.0)  # EKF origin 4 m below home
    obs = read_obstacles(FIXTURES / "obstacles-geo.toml", origin, home=HOME)
    assert obs[0].down_m == pytest.approx(-29.0)  # sphere centre 609 m AMSL
    assert obs[1].down_m == pytest.approx(-4.0)  # dome base 0 m above home (584 m)
    assert obs[2].down_m == pytest.approx(-4.0)  # mast base 584 m AMSL


def test_a_scenario_file_is_an_obstacles_file() -> None:
    scenario = SCENARIO_DIR / "paper-figure8-hemisphere.toml"
    assert read_obstacles(scenario) == load_scenario(scenario).obstacles


def _write_geojson(tmp_path: Path, edit: Any) -> Path:
    data = json.loads((FIXTURES / "obstacles.geojson").read_text())
    edit(data)
    path = tmp_path / "bad.geojson"
    path.write_text(json.dumps(data))
    return path


def test_bad_obstacle_files(tmp_path: Path) -> None:
    assert _one_line_error(read_obstacles, tmp_path / "none.geojson", HOME).endswith("none.geojson: no such file")
    text = _one_line_error(read_obstacles, FIXTURES / "obstacles-geo.toml")
    assert "obstacles-geo.toml: obstacles[0]: a geodetic obstacle (lat_deg/lon_deg) needs an origin" in text

    def three_d(data: dict[str, Any]) -> None:
        data["features"][1]["geometry"]["coordinates"].append(584.0)

    text = _one_line_error(read_obstacles, _write_geojson(tmp_path, three_d), HOME)
    assert "bad.geojson: features[1].geometry.coordinates: a third coordinate is a height above the" in text

    def no_base(data: dict[str, Any]) -> None:
        del data["features"][2]["properties"]["base_alt_amsl_m"]

    text = _one_line_error(read_obstacles, _write_geojson(tmp_path, no_base), HOME)
    assert "features[2].properties: give exactly one of base_alt_amsl_m (AMSL) or base_alt_rel_m" in text

    def wrong_alt(data: dict[str, Any]) -> None:
        data["features"][0]["properties"]["base_alt_rel_m"] = 3.0

    text = _one_line_error(read_obstacles, _write_geojson(tmp_path, wrong_alt), HOME)
    assert "features[0].properties.base_alt_rel_m: does not apply to a sphere" in text

    def polygon(data: dict[str, Any]) -> None:
        data["features"][0]["geometry"] = {"type": "Polygon", "coordinates": [[[149.1, -35.3]] * 4]}

    text = _one_line_error(read_obstacles, _write_geojson(tmp_path, polygon), HOME)
    assert "features[0].geometry: the polygon has no area" in text

    def bad_radius(data: dict[str, Any]) -> None:
        data["features"][1]["properties"]["radius_m"] = -1.0

    assert "bad.geojson: features[1].properties.radius_m: must be positive" in _one_line_error(
        read_obstacles, _write_geojson(tmp_path, bad_radius), HOME
    )

    toml = tmp_path / "bad.toml"
    head = '[[obstacles]]\nshape = "sphere"\nlat_deg = -35.36\nlon_deg = 149.16\nradius_m = 5\n'
    toml.write_text(head + "alt_amsl_m = nan\n")
    assert "bad.toml: obstacles[0].alt_amsl_m: must be a finite number, got nan" in _one_line_error(
        read_obstacles, toml, HOME
    )
    toml.write_text(head + "alt_msl_m = 5\n")
    assert "bad.toml: obstacles[0]: unknown field 'alt_msl_m'" in _one_line_error(read_obstacles, toml, HOME)
