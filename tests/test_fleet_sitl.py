"""Fleets over MAVLink (issue 14): ``sitl-plant --vehicles N`` as a real subprocess, one bridge or one per vehicle."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest_plant import free_udp_port, mavutil_link, plant, plant_env
from shared_runs import shared_run

from apf_mav.core.geo import GeoOrigin, geodetic_to_ned
from apf_mav.formats.trajectory import read_csv

ROOT = Path(__file__).resolve().parent.parent
HOME = GeoOrigin(-35.363261, 149.165230, 584.0)


def apf(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=plant_env(), cwd=ROOT)  # fmt: skip


@pytest.fixture(scope="module")
def swap_runs(tmp_path_factory):
    def build(out: Path) -> None:
        for bridges in ("one", "process"):
            p = apf("sitl", "fleet-swap-4", "--bridges", bridges, "--out", str(out / bridges), "--quiet")
            assert p.returncode == 0, p.stderr + (out / bridges / "plant.log").read_text()

    return shared_run(tmp_path_factory, "fleet-swap", build)


def test_the_four_way_swap_flies_through_mavlink_without_loss_of_separation(swap_runs) -> None:
    s = json.loads((swap_runs / "one" / "summary.json").read_text())
    assert s["success"], s["failures"]
    assert s["min_separation_m"] >= 15.0
    assert s["driver"] == "sitl-lockstep, bridges one"
    assert [v["system_id"] for v in s["vehicles"]] == [1, 2, 3, 4]
    assert (swap_runs / "one" / "flight.tlog").stat().st_size > 100_000  # one tlog, the whole fleet
    assert "4 vehicles x" in (swap_runs / "one" / "plant.log").read_text()


def test_one_bridge_process_per_vehicle_flies_the_same_tracks(swap_runs) -> None:
    """Lockstep: the fleet flown by one process and by four give the same tracks (the issue allows 0.5 m)."""
    for name in ("sw", "nw", "ne", "se"):
        one = {round(r.t_s, 3): r for r in read_csv(swap_runs / "one" / name / "trajectory.csv")}
        per = {round(r.t_s, 3): r for r in read_csv(swap_runs / "process" / name / "trajectory.csv")}
        common = set(one) & set(per)
        assert len(common) >= len(one) - 2
        assert max(math.dist(one[t][1:4], per[t][1:4]) for t in common) < 0.5
        assert (swap_runs / "process" / name / "flight.tlog").stat().st_size > 10_000


def test_an_ads_b_intruder_through_the_plant_is_passed_on_the_right(tmp_path) -> None:
    """traffic-head-on over MAVLink: the plant forwards the intruder as ADSB_VEHICLE, the bridge gives way."""
    p = apf("sitl", "traffic-head-on", "--out", str(tmp_path), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["success"], s["failures"]
    (pair,) = s["intruders"]
    assert pair["min_separation_m"] >= 15.0
    assert pair["vehicle_at"][1] > pair["intruder_at"][1] + 15.0  # north-bound, it passed to the east: right
    p = apf("replay", str(tmp_path / "flight.tlog"), "--out", str(tmp_path / "replay"), "--quiet")
    assert p.returncode == 0, p.stderr
    c = json.loads((tmp_path / "replay" / "summary.json").read_text())["commands"]
    assert c["exact_float32"]["matches"] == c["exact_float32"]["of"] > 500  # the ADS-B reports re-heard


def test_one_endpoint_carries_every_vehicle_and_routes_by_target() -> None:
    port = free_udp_port()
    m = mavutil_link(port)
    try:
        with plant("--vehicles", "2", "--start", "0,0,50,0,15", "--start", "0,200,50,0,15",
                   "--intruder", "500,0,50,180,20", "--speedup", "5", port=port):  # fmt: skip
            seen: set[int] = set()
            adsb = None
            end = time.monotonic() + 8.0
            while time.monotonic() < end and (seen != {1, 2} or adsb is None):
                msg = m.recv_match(blocking=True, timeout=0.1)
                if msg is None:
                    continue
                if msg.get_type() == "HEARTBEAT":
                    seen.add(msg.get_srcSystem())
                if msg.get_type() == "ADSB_VEHICLE":
                    adsb = msg
            assert seen == {1, 2}
            assert adsb is not None and adsb.ICAO_address == 0xA00001 and adsb.flags & 0x8F == 0x8F
            n, e, _ = geodetic_to_ned(adsb.lat / 1e7, adsb.lon / 1e7, adsb.altitude / 1000, HOME)
            assert n < 500.0 and abs(e) < 1.0 and abs(adsb.heading - 18000) <= 1 and adsb.hor_velocity == 2000
            m.mav.param_request_read_send(2, 1, b"SYSID_THISMAV", -1)
            value = None
            end = time.monotonic() + 5.0
            while time.monotonic() < end and value is None:
                msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is not None and msg.param_id == "SYSID_THISMAV":
                    value = (msg.get_srcSystem(), msg.param_value)
            assert value == (2, 2.0)  # only vehicle 2 answered, with its own id
    finally:
        m.close()


def test_an_endpoint_per_vehicle_hears_the_others_positions() -> None:
    base = free_udp_port()
    links = [mavutil_link(base), mavutil_link(base + 1)]
    try:
        with plant("--vehicles", "2", "--start", "0,0,50,0,15", "--start", "0,200,50,0,15", "--endpoint-per-vehicle",
                   "--speedup", "5", port=base):  # fmt: skip
            for k, m in enumerate(links):
                systems: dict[str, set[int]] = {"HEARTBEAT": set(), "GLOBAL_POSITION_INT": set()}
                end = time.monotonic() + 8.0
                while time.monotonic() < end and systems["GLOBAL_POSITION_INT"] != {1, 2}:
                    msg = m.recv_match(blocking=True, timeout=0.1)
                    if msg is not None and msg.get_type() in systems:
                        systems[msg.get_type()].add(msg.get_srcSystem())
                assert systems["HEARTBEAT"] == {k + 1}  # its own vehicle
                assert systems["GLOBAL_POSITION_INT"] == {1, 2}  # and the other's position
    finally:
        for m in links:
            m.close()


BAD = [
    (["--vehicles", "2", "--start", "0,0,50,0,15"], "--start: give one --start per vehicle: 2 vehicles, 1 starts"),
    (["--start", "0,0,50,0,15", "--start", "0,9,50,0,15"], "--start: one start per vehicle: more than one needs"),
    (["--intruder", "0,0,50,0,15"], "--intruder: needs --vehicles N"),
    (["--vehicles", "1", "--start", "0,0,50,0,15", "--intruder", "0,0,50,0,900"], "speed must be within (0, 350]"),
    (["--vehicles", "1", "--start", "0,0,50,0,15", "--intruder", "0,0,nan,0,15"], "every field must be a finite"),
    (["--vehicles", "1", "--start", "0,0,50,0,15", "--loss", "0.1"], "faults and signing are for a single vehicle"),
    (["--vehicles", "0"], "--vehicles: must be 1..64, got 0"),
]


@pytest.mark.parametrize("args, says", BAD)
def test_bad_fleet_plant_arguments_are_one_line(args: list[str], says: str) -> None:
    p = subprocess.run([sys.executable, "-m", "sitl_plant.cli", "--quiet", *args], capture_output=True, text=True,
                       timeout=20, env=plant_env(), cwd=ROOT)  # fmt: skip
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], p.stderr


def test_fly_flies_several_vehicles_of_a_fleet_through_one_link(tmp_path) -> None:
    """``apf-mav fly --mission FLEET --target-system 1,2,3,4`` against a real-time fleet plant (x3)."""
    port = free_udp_port()
    starts = ["--start=-150,-150,50,45,15", "--start=150,-150,50,135,15", "--start=150,150,50,225,15",
              "--start=-150,150,50,315,15"]  # fmt: skip
    with plant("--vehicles", "4", *starts, "--start-mode", "GUIDED", "--rate", "25", "--speedup", "3",
               "--truth", str(tmp_path / "truth.csv"), port=port):  # fmt: skip
        p = apf("fly", "--connect", f"udpin:127.0.0.1:{port}", "--mission", "fleet-swap-4", "--target-system",
                "1,2,3,4", "--upload", "--engage", "--tlog", str(tmp_path / "fleet.tlog"), "--quiet", timeout=90)
    assert p.returncode == 0, p.stderr
    tracks = [{round(r.t_s, 2): (r.north_m, r.east_m, r.alt_m) for r in read_csv(tmp_path / f"truth-{k}.csv")}
              for k in (1, 2, 3, 4)]  # fmt: skip
    closest = min(math.dist(a[t], b[t]) for i, a in enumerate(tracks) for b in tracks[i + 1:] for t in a
                  if t in b and 2.0 < t < 30.0)  # fmt: skip
    assert closest >= 15.0
    assert tmp_path.joinpath("fleet.tlog").stat().st_size > 50_000


FLY_BAD = [
    (["--mission", "fleet-swap-4"], "--mission: a fleet file: say which vehicles with --target-system"),
    (["--mission", "fleet-swap-4", "--target-system", "1,9"], "the fleet fleet-swap-4 has no vehicle with system id 9"),
    (["--mission", "paper-figure8", "--target-system", "1,2"], "several vehicles fly a fleet --mission"),
    (["--mission", "fleet-swap-4", "--target-system", "1,1"], "--target-system: names a vehicle twice"),
    (["--mission", "paper-figure8", "--target-system", "0"], "--target-system: must be system ids 1..255"),
    (["--mission", "paper-figure8", "--separation", "-1"], "--separation: must be a positive number of metres"),
]  # fmt: skip


@pytest.mark.parametrize("args, says", FLY_BAD)
def test_bad_fleet_fly_arguments_are_one_line(args: list[str], says: str) -> None:
    p = apf("fly", "--connect", "udpin:127.0.0.1:1", *args, "--wait-s", "0.5", timeout=20)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], p.stderr


def test_a_fleet_log_replays_each_vehicle_with_the_traffic_it_heard(swap_runs, tmp_path) -> None:
    """The one bridge's tlog holds four sessions: replay re-computes each vehicle's commands, with the others'
    positions as the session heard them (from its flight note on), bit for bit; so does one bridge process's."""
    p = apf("replay", str(swap_runs / "one" / "flight.tlog"), "--out", str(tmp_path / "one"), "--quiet")
    assert p.returncode == 0, p.stderr
    for k in (1, 2, 3, 4):
        c = json.loads((tmp_path / "one" / f"vehicle-{k}" / "summary.json").read_text())["commands"]
        assert c["exact_float32"]["matches"] == c["exact_float32"]["of"] > 700
    p = apf("replay", str(swap_runs / "process" / "nw" / "flight.tlog"), "--out", str(tmp_path / "nw"), "--quiet")
    assert p.returncode == 0, p.stderr
    c = json.loads((tmp_path / "nw" / "summary.json").read_text())["commands"]
    assert c["exact_float32"]["matches"] == c["exact_float32"]["of"] > 700
    p = apf("replay", str(swap_runs / "one" / "flight.tlog"), "--vehicle", "9", "--out", str(tmp_path / "9"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
