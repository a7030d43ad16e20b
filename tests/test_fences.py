"""Fences (issue 13): MAVLink fence items, a .plan geoFence and GeoJSON zones become the same obstacles; the
plant stores and serves them as ArduPlane does; the bridge downloads them and flies around them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from conftest_plant import gcs_upload, mavutil_link, plant

from apf_mav.core.field import Obstacle, polygon_obstacle
from apf_mav.core.geo import GeoOrigin
from apf_mav.drivers.bridge import Bridge
from apf_mav.drivers.replay.setup import ReplayOptions
from apf_mav.drivers.replay.tlog import scan_tlog_setup
from apf_mav.drivers.session import FlightSession, SessionConfig
from apf_mav.drivers.sitl import free_udp_port
from apf_mav.errors import InputError
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.fences import Fence, fence_from_items, fence_from_plan, fence_items, obstacle_zones
from apf_mav.formats.missions import MissionItem
from apf_mav.formats.obstacles import read_obstacles
from apf_mav.formats.resolve import MissionSpec, ObstacleSpec
from apf_mav.formats.scenario import load_scenario
from apf_mav.mavlink.dialect import ARDUPILOTMEGA
from sitl_plant.fence import stored

ml = ARDUPILOTMEGA.module
ROOT = Path(__file__).resolve().parent.parent
FENCES = Path(__file__).parent / "fixtures" / "fences"
PLAN, GEOJSON, SCENARIO = FENCES / "figure8-fence.plan", FENCES / "figure8-fence.geojson", FENCES / "figure8-fence.toml"
HOME = GeoOrigin(-35.363261, 149.165230, 584.0)  # the plant's home and origin (and the fixtures')


def same_obstacles(a: tuple[Obstacle, ...], b: tuple[Obstacle, ...], tol_m: float) -> None:
    """Shape by shape, position, size and vertices within ``tol_m`` (names aside)."""
    assert [o.shape for o in a] == [o.shape for o in b]
    for x, y in zip(a, b, strict=True):
        for key in ("north_m", "east_m", "down_m", "radius_m", "height_m"):
            u, v = getattr(x, key), getattr(y, key)
            assert u == v or abs(u - v) <= tol_m, (key, x, y)
        assert len(x.vertices) == len(y.vertices)
        for p, q in zip(x.vertices, y.vertices, strict=True):
            assert math.dist(p, q) <= tol_m, (x, y)


def plan_obstacles() -> tuple[Obstacle, ...]:
    return read_obstacles(PLAN, HOME)


# ----------------------------------------------------------------------------------------------- formats


def test_the_same_fence_from_a_plan_geojson_mavlink_items_and_the_scenario() -> None:
    """Two exclusion circles and one polygon: from the .plan, from GeoJSON and through MAVLink fence items,
    unbounded columns and a prism; the scenario of the same zones in local metres agrees to the fixtures'
    1e-7 degrees (1 cm)."""
    from_plan = plan_obstacles()
    assert [o.shape for o in from_plan] == ["prism", "cylinder", "cylinder"]  # QGC lists polygons first
    assert all(o.height_m == math.inf for o in from_plan)
    same_obstacles(read_obstacles(GEOJSON, HOME)[2:] + read_obstacles(GEOJSON, HOME)[:2], from_plan, 1e-6)
    items = fence_items(fence_from_plan(json.loads(PLAN.read_text()), str(PLAN)))
    assert [it.command for it in items] == [5002] * 4 + [5004] * 2
    assert all(it.params[0] == 4 for it in items[:4])
    same_obstacles(fence_from_items(items).obstacles(HOME), from_plan, 1e-6)
    local = load_scenario(str(SCENARIO)).obstacles
    same_obstacles(from_plan, local[2:] + local[:2], 0.01)


def test_solids_and_keep_ins_travel_as_fence_items_and_come_back_from_arduplane_as_columns() -> None:
    """apf-mav's extension carries a scenario's finite shapes; ArduPlane keeps only type, position and radius or
    count (MissionItemProtocol_Fence.cpp), so what it serves back is the standard column."""
    square = ((0.0, 0.0), (0.0, 20.0), (20.0, 20.0), (20.0, 0.0))
    obstacles = (
        Obstacle("sphere", 30.0, -40.0, -25.0, 8.0, name="balloon"),
        Obstacle("hemisphere", -50.0, 10.0, 0.0, 15.0, name="dome"),
        Obstacle("cylinder", 80.0, 80.0, 2.0, 6.0, 35.0, name="tower"),
        polygon_obstacle("prism", square, -3.0, 12.0, name="hangar"),
        Obstacle("keep-in", 0.0, 0.0, 0.0, 400.0, name="field"),
        polygon_obstacle("keep-in", ((-300.0, -300.0), (-300.0, 300.0), (300.0, 300.0), (300.0, -300.0))),
    )
    items = fence_items(Fence("test", obstacle_zones(obstacles, HOME)))
    assert [it.command for it in items] == [5004, 5004, 5004] + [5002] * 4 + [5003] + [5001] * 4
    back = fence_from_items(items).obstacles(HOME)
    same_obstacles(back, obstacles, 0.01)
    served = fence_from_items([stored(_record(it)) for it in items]).obstacles(HOME)
    assert [o.shape for o in served] == ["sphere", "hemisphere", "cylinder", "prism", "keep-in", "keep-in"]
    standard = [it._replace(frame=0, z=0.0, params=(it.params[0], 0.0, 0.0, 0.0)) for it in items]
    columns = fence_from_items(standard).obstacles(HOME)
    assert [o.shape for o in columns] == ["cylinder"] * 3 + ["prism", "keep-in", "keep-in"]
    assert all(o.height_m == math.inf for o in columns[:4])


def _record(it: MissionItem) -> Any:
    from apf_mav.mavlink.messages import MissionItemInt

    p = it.params
    return MissionItemInt(1, 1, it.seq, it.frame, it.command, 0, 1, p[0], p[1], p[2], p[3], it.x, it.y, it.z, 1)


def _items() -> list[MissionItem]:
    return fence_items(fence_from_plan(json.loads(PLAN.read_text()), str(PLAN)))


@pytest.mark.parametrize("change, says", [
    (lambda its: its[:3] + its[4:], "item 3 command: CIRCLE_EXCLUSION inside a polygon of 4 vertices"),
    (lambda its: its[:3], "the polygon ends after 3 of its 4 vertices"),
    (lambda its: [its[0]._replace(params=(2.0, 0, 0, 0))] + its[1:], "item 0 param1: a polygon's vertex count must"),
    (lambda its: its[:1] + [its[1]._replace(params=(5.0, 0, 0, 0))] + its[2:], "vertex count 5 inside a polygon of 4"),
    (lambda its: its[:4] + [its[4]._replace(params=(0.0, 0, 0, 0))], "item 4 param1: must be a positive number"),
    (lambda its: [its[0]._replace(frame=1)] + its[1:], "item 0 frame: a fence item needs a global frame"),
    (lambda its: [its[0]._replace(command=16)] + its[1:], "item 0 command: 16 is not a fence command"),
    (lambda its: [its[0]._replace(x=950_000_000)] + its[1:], "item 0.lat: must be within -90..90"),
    (lambda its: its + [its[4]._replace(command=5000)] * 2, "item 7 command: a second FENCE_RETURN_POINT"),
    (lambda its: its[:4] + [its[4]._replace(params=(6.0, 0.0, 7.0, 0.0))], "item 4 param3: unknown apf-mav shape"),
    (lambda its: its[:4] + [its[4]._replace(params=(6.0, 0.0, 3.0, -1.0), frame=6)], "item 4 param4: a cylinder's"),
])  # fmt: skip
def test_bad_fence_items_are_one_line_naming_the_item(change, says) -> None:
    with pytest.raises(InputError) as exc:
        fence_from_items(change(_items()), "vehicle fence")
    assert says in str(exc.value) and "\n" not in str(exc.value)


def _bad(tmp_path: Path, src: Path, key: str, change) -> str:  # type: ignore[no-untyped-def]
    """The one-line error of ``src`` with ``change`` made to its ``key`` part."""
    data = json.loads(src.read_text())
    change(data[key])
    path = tmp_path / f"bad{src.suffix}"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError) as exc:
        read_obstacles(path, HOME)
    assert "\n" not in str(exc.value)
    return str(exc.value)


def _bad_plan(tmp_path: Path, change) -> str:  # type: ignore[no-untyped-def]
    return _bad(tmp_path, PLAN, "geoFence", change)


def test_bad_plan_fences_and_geojson_zones_are_one_line(tmp_path: Path) -> None:
    assert "bad.plan: geoFence.circles[1].circle.radius: must be a positive number" in _bad_plan(
        tmp_path, lambda f: f["circles"][1]["circle"].update(radius=-5))
    assert "bad.plan: geoFence.polygons[0].polygon: needs 3..255 vertices, got 2" in _bad_plan(
        tmp_path, lambda f: f["polygons"][0].update(polygon=f["polygons"][0]["polygon"][:2]))
    assert "geoFence.polygons[0].inclusion: must be true or false" in _bad_plan(
        tmp_path, lambda f: f["polygons"][0].update(inclusion="yes"))
    assert "geoFence.circles[0].circle.center.lat: must be within -90..90" in _bad_plan(
        tmp_path, lambda f: f["circles"][0]["circle"].update(center=[95.0, 149.0]))
    assert "bad.plan: geoFence.polygons[0]: the polygon's edges 0 and 2 cross" in _bad_plan(
        tmp_path, lambda f: f["polygons"][0]["polygon"].insert(1, f["polygons"][0]["polygon"].pop(2)))

    def geo(change) -> str:  # type: ignore[no-untyped-def]
        return _bad(tmp_path, GEOJSON, "features", change)

    assert "features[0].properties.fence: must be 'exclusion' or 'inclusion'" in geo(
        lambda fs: fs[0]["properties"].update(fence="maybe"))
    assert "features[1].properties.radius_m: must be a positive number" in geo(
        lambda fs: fs[1]["properties"].pop("radius_m"))
    assert "a polygon with holes (1) is not a fence zone" in geo(
        lambda fs: fs[2]["geometry"]["coordinates"].append(fs[2]["geometry"]["coordinates"][0]))
    assert "features[2].properties: a prism needs exactly one of base_alt_rel_m" in geo(
        lambda fs: fs[2]["properties"].update(height_m=20.0))
    assert "features[2].geometry: the polygon's edges" in geo(
        lambda fs: fs[2]["geometry"]["coordinates"][0].insert(1, fs[2]["geometry"]["coordinates"][0].pop(2)))


def test_a_geojson_building_is_a_finite_prism() -> None:
    data = json.loads(GEOJSON.read_text())
    data["features"][2]["properties"].update(height_m=25.0, base_alt_amsl_m=586.0)
    (ob,) = [o for o in _read_geojson(data) if o.shape == "prism"]
    assert ob.height_m == pytest.approx(25.0) and ob.down_m == pytest.approx(-2.0)


def _read_geojson(data: Any) -> tuple[Obstacle, ...]:
    from apf_mav.formats.obstacles import ObstacleFile

    return ObstacleFile("test.geojson", "geojson", data).place(HOME)


# ----------------------------------------------------------------------------------------------- the plant


def _transfer(gcs: Any, items: list[MissionItem], mission_type: int = 1, texts: list[str] | None = None) -> Any:
    """Upload ``items`` as ``mission_type``; the MISSION_ACK (None if none came); STATUSTEXTs into ``texts``."""

    def send(seq: int) -> None:
        it = items[seq]
        gcs.mav.mission_item_int_send(1, 1, seq, it.frame, it.command, 0, 1, *it.params, it.x, it.y, it.z,
                                      mission_type)  # fmt: skip

    return gcs_upload(gcs, len(items), send, mission_type, texts)


def _download(gcs: Any, mission_type: int = 1) -> list[Any]:
    gcs.mav.mission_request_list_send(1, 1, mission_type)
    msg = gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
    assert msg is not None and msg.mission_type == mission_type
    out = []
    for seq in range(msg.count):
        gcs.mav.mission_request_int_send(1, 1, seq, mission_type)
        item = gcs.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5)
        assert item is not None and item.seq == seq and item.mission_type == mission_type
        out.append(item)
    return out


def test_the_plant_stores_checks_and_serves_the_fence_as_arduplane() -> None:
    """Real UDP, real pymavlink as the ground station: a .plan's fence in, the same zones out in ArduPlane's
    form (frame 0, z and params 2-4 zero); a bad fence refused with ArduPlane's result and text; then the
    bridge's `--obstacles vehicle` downloads it."""
    pb, pg = free_udp_port(), free_udp_port()
    gcs = mavutil_link(pg)
    with plant("--out", f"udpout:127.0.0.1:{pg}", "--airborne", "60", "--speedup", "4", port=pb):
        assert gcs.wait_heartbeat(timeout=10) is not None
        items = _items()
        assert _transfer(gcs, items).type == ml.MAV_MISSION_ACCEPTED
        back = _download(gcs)
        assert [(m.command, m.x, m.y, m.param1) for m in back] == [(i.command, i.x, i.y, i.params[0]) for i in items]
        assert all(m.frame == 0 and m.z == 0 and m.param2 == m.param3 == m.param4 == 0 for m in back)
        same_obstacles(fence_from_items(back).obstacles(HOME), plan_obstacles(), 1e-6)
        # ArduPlane's refusals (MissionItemProtocol_Fence.cpp, AC_PolyFence_loader::validate_fence)
        two = [it._replace(params=(2.0, 0, 0, 0)) for it in items[:2]]
        texts: list[str] = []
        assert _transfer(gcs, two, texts=texts).type == ml.MAV_MISSION_ERROR
        assert "Invalid vertex count (2)" in texts
        assert _transfer(gcs, [items[0]._replace(frame=1)]).type == ml.MAV_MISSION_UNSUPPORTED_FRAME
        assert _transfer(gcs, [items[4]._replace(command=16)]).type == ml.MAV_MISSION_UNSUPPORTED
        assert len(_download(gcs)) == 6  # nothing refused replaced the stored fence
        cfg = SessionConfig(airframe=builtin_airframe(), mission=MissionSpec("vehicle", "vehicle"),
                            obstacles=ObstacleSpec("vehicle"), wait_s=10.0)  # fmt: skip
        _transfer(gcs, [MissionItem(0, 0, 16, 0, 0, 0.0), MissionItem(1, 6, 16, -353627203, 1491658901, 30.0)], 0)
        session = FlightSession(cfg)
        bridge = Bridge(f"udpin:127.0.0.1:{pb}", [session], status=False)
        deadline = time.monotonic() + 20.0
        bridge.abort_if = lambda: "loaded" if session.setup.mission is not None else (
            "timeout" if time.monotonic() > deadline else None)  # fmt: skip
        bridge.run()
        assert session.setup.failure is None and session.setup.mission is not None
        same_obstacles(session.setup.obstacles, plan_obstacles(), 1e-6)
        # and cleared: an upload of none
        assert _transfer(gcs, []).type == ml.MAV_MISSION_ACCEPTED
        assert _download(gcs) == []


# ----------------------------------------------------------------------------------------------- flown


def test_sitl_flies_around_the_fence_it_uploaded_and_its_log_holds_it(tmp_path: Path) -> None:
    """`apf-mav sitl` puts the scenario's two circles and polygon on the plant as a standard fence, downloads it,
    flies the figure eight around it with >= 5 m clearance; the log's fence is the .plan's, and replay rebuilds
    every command from the log alone."""
    out = tmp_path / "sitl"
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", str(SCENARIO), "--lockstep", "--out", str(out)],
                       capture_output=True, text=True, timeout=180, cwd=ROOT)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    assert "uploading the mission (4 waypoints) and the fence (3 zones)" in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"], summary["failures"]
    assert len(summary["obstacles"]) == 3 and all(o["min_clearance_m"] >= 5.0 for o in summary["obstacles"])
    setup = scan_tlog_setup(ReplayOptions(out / "flight.tlog"))
    assert setup.fence_items is not None and setup.positions == "LOCAL"
    assert all(it.params[2] == 0 for it in setup.fence_items)  # standard zones: no apf-mav extension needed
    logged = fence_from_items(setup.fence_items).obstacles(HOME)
    same_obstacles(logged[2:] + logged[:2] if logged[0].shape == "cylinder" else logged, plan_obstacles(), 0.01)
    r = subprocess.run([sys.executable, "-m", "apf_mav.cli", "replay", str(out / "flight.tlog"), "--out",
                        str(tmp_path / "replay"), "--quiet"], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert rep["commands"]["exact_float32"] == {"matches": summary["commands_sent"], "of": summary["commands_sent"]}
    assert len(rep["obstacles"]) == 3
