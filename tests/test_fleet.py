"""Fleets (issue 14): fleet files, the one-process fleet engine, the built-ins, the encounter generator."""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path

import pytest

from apf_mav.cli import main
from apf_mav.drivers.fleet_sim import fly_fleet, run_fleet
from apf_mav.drivers.sim import fly
from apf_mav.errors import InputError
from apf_mav.formats.fleet import BUILTIN_FLEETS, fleet_from_mapping, is_fleet, load_fleet

SCENARIOS = Path(__file__).parent.parent / "apf_mav" / "scenarios"

HEAD_ON = """
name = "pair-head-on"
duration_s = 60.0
[[vehicle]]
system_id = 1
start = {north_m = 0.0, east_m = 0.0, alt_m = 50.0, heading_deg = 0.0, speed_mps = 15.0}
mission = {waypoints = [[400.0, 0.0, 50.0]]}
[[vehicle]]
system_id = 2
start = {north_m = 400.0, east_m = 0.0, alt_m = 50.0, heading_deg = 180.0, speed_mps = 15.0}
mission = {waypoints = [[0.0, 0.0, 50.0]]}
"""


@pytest.mark.parametrize("name", BUILTIN_FLEETS)
def test_the_built_in_fleets_fly_to_success_without_loss_of_separation(name: str) -> None:
    fleet = load_fleet(name)
    s = run_fleet(fleet).summary
    assert s["success"], s["failures"]
    assert s["min_separation_m"] >= s["protected_radius_m"] == 15.0
    assert len(s["pairs"]) == len(fleet.vehicles) * (len(fleet.vehicles) - 1) // 2
    assert all(v["waypoints_reached"] == v["waypoints"] for v in s["vehicles"])


def test_the_four_way_swap_is_a_real_conflict_without_the_traffic_field() -> None:
    """Blind to each other, the four aircraft of fleet-swap-4 meet at the centre: the built-in tests something."""
    rows = fly_fleet(load_fleet("fleet-swap-4"), see_traffic=False)
    t_mid = {name: min(rs, key=lambda r: math.hypot(r.north_m, r.east_m)) for name, rs in rows.items()}
    assert all(math.hypot(r.north_m, r.east_m) < 2.0 for r in t_mid.values())


def test_a_head_on_pair_both_turn_right() -> None:
    fleet = fleet_from_mapping(tomllib.loads(HEAD_ON), "pair")
    result = run_fleet(fleet)
    s = result.summary
    assert s["success"], s["failures"]
    (pair,) = s["pairs"]
    assert pair["min_separation_m"] >= 15.0
    north_bound, south_bound = pair["a_at"], pair["b_at"]
    assert north_bound[1] > 5.0 and south_bound[1] < -5.0  # each gave way to its own right: east, west
    assert north_bound[1] == pytest.approx(-south_bound[1], abs=0.5)  # the rule is symmetric


def test_a_fleet_of_one_without_intruders_flies_exactly_apf_mav_sim() -> None:
    from apf_mav.formats.scenario import load_scenario

    sc = load_scenario("paper-figure8-hemisphere")
    data = tomllib.loads((SCENARIOS / "paper-figure8-hemisphere.toml").read_text())
    data["vehicle"] = [{"system_id": 7, "name": "solo", "start": data.pop("start"), "mission": data.pop("mission")}]
    fleet = fleet_from_mapping(data, "solo-fleet")
    assert fly_fleet(fleet)["solo"] == fly(sc)


def test_a_vehicle_takes_its_own_gains_over_the_fleets() -> None:
    data = tomllib.loads(HEAD_ON)
    data["gains"] = {"attraction_n_per_m": 3.0, "repulsion_n": 40.0}
    data["vehicle"][1]["gains"] = {"attraction_n_per_m": 5.0}
    a, b = fleet_from_mapping(data, "g").vehicles
    assert (a.scenario.gains.attraction_n_per_m, a.scenario.gains.repulsion_n) == (3.0, 40.0)
    assert (b.scenario.gains.attraction_n_per_m, b.scenario.gains.repulsion_n) == (5.0, 40.0)
    assert a.name == "vehicle-1" and b.system_id == 2


BAD_FLEETS = [
    (lambda d: d["vehicle"][1].update(system_id=1), "vehicle[1].system_id: 1 is vehicle[0]'s too: one id per vehicle"),
    (lambda d: d["vehicle"][1].pop("mission"), "vehicle[1] (system 2): has no mission"),
    (lambda d: d["vehicle"][0].update(system_id=0), "vehicle[0].system_id: must be a whole number 1..255, got 0"),
    (lambda d: d["vehicle"][0].update(wings=2), "vehicle[0]: unknown field 'wings'"),
    (lambda d: d["vehicle"][0]["start"].update(speed_mps=-3.0),
     "vehicle[0] (system 1): start.speed_mps: must be positive"),
    (lambda d: d.update(start={"north_m": 0.0}), "start: a fleet file gives each [[vehicle]] its own start"),
    (lambda d: d.update(separation_m=0.0), "separation_m: must be positive"),
    (lambda d: d.update(intruder=[{"north_m": 0.0, "east_m": 0.0, "alt_m": 50.0, "heading_deg": 0.0,
                                   "speed_mps": math.nan}]), "intruder[0].speed_mps: must be a finite number"),
    (lambda d: d.update(intruder=[{"north_m": 0.0, "east_m": 0.0, "alt_m": 50.0, "heading_deg": 0.0,
                                   "speed_mps": 900.0}]), "intruder[0].speed_mps: must be within (0, 350] m/s"),
    (lambda d: d["vehicle"][1].update(name="vehicle-1"), "two vehicles share a name"),
]  # fmt: skip


@pytest.mark.parametrize("spoil, says", BAD_FLEETS)
def test_bad_fleet_files_are_one_line(spoil, says: str) -> None:
    data = tomllib.loads(HEAD_ON)
    spoil(data)
    with pytest.raises(InputError, match=re.escape(says)):
        fleet_from_mapping(data, "bad")


def test_apf_mav_sim_flies_a_fleet_file_and_writes_each_vehicles_outputs(tmp_path, capsys) -> None:
    f = tmp_path / "pair.toml"
    f.write_text(HEAD_ON)
    assert is_fleet(f) and is_fleet("fleet-swap-4") and not is_fleet("paper-figure8")
    out = tmp_path / "out"
    assert main(["sim", str(f), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fleet"] == "pair-head-on" and summary["success"]
    for name in ("vehicle-1", "vehicle-2"):
        assert (out / name / "trajectory.csv").stat().st_size > 1000
        assert json.loads((out / name / "summary.json").read_text())["system_id"] in (1, 2)
    text = capsys.readouterr().out
    assert "pair-head-on: SUCCESS, 2 vehicles, min separation" in text and "vehicle-1-vehicle-2:" in text


def test_bad_fleet_file_on_the_command_line_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(HEAD_ON.replace("system_id = 2", "system_id = 1"))
    assert main(["sim", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["apf-mav: error: vehicle[1].system_id: 1 is vehicle[0]'s too: one id per vehicle"]


# ------------------------------------------------------------------------------ the encounter benchmark's generator
def test_seeded_encounters_are_conflicts_blind_and_resolved_with_the_traffic_field() -> None:
    """The benchmark's seed (tools/bench_encounters.py, seed 14): the first 16 encounters, each a loss of
    separation when the aircraft are blind to each other, each resolved with the traffic field."""
    from encounters import encounter, score

    blind = [score(i, encounter(14, i), see_traffic=False) for i in range(16)]
    seeing = [score(i, encounter(14, i)) for i in range(16)]
    assert sum(not s.success for s in blind) >= 12  # the offsets leave a few passing clear by chance
    assert all(s.success for s in seeing), [s.failures for s in seeing if not s.success]
    kinds = {(s.aircraft, s.noncooperative) for s in seeing}
    assert {(2, False), (3, False), (3, True)} <= kinds


def test_encounters_are_reproducible() -> None:
    from encounters import encounter

    assert encounter(14, 5) == encounter(14, 5)
    assert encounter(14, 5) != encounter(14, 6)
