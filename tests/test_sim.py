"""Both paper scenarios meet their bars, and the trajectory obeys the model it claims."""

import csv
import json
import math

import pytest

from apf_mav.cli import main
from apf_mav.core.frames import wrap_pi

SCENARIOS = ["paper-figure8", "paper-figure8-hemisphere"]


@pytest.fixture(scope="module", params=SCENARIOS)
def flown(request, tmp_path_factory) -> tuple[str, list[dict[str, float]], dict]:
    out = tmp_path_factory.mktemp(request.param)
    rc = main(["sim", request.param, "--out", str(out), "--quiet"])
    with open(out / "trajectory.csv", newline="") as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0, summary["failures"]
    return request.param, rows, summary


def test_csv_has_the_documented_columns(flown):
    _, rows, _ = flown
    required = ("t_s north_m east_m alt_m heading_rad speed_mps gamma_rad bank_rad thrust_n load_factor "
                "gamma_cmd_rad bank_cmd_rad thrust_cmd_n wp_index").split()  # fmt: skip
    assert all(c in rows[0] for c in required)
    dt = rows[1]["t_s"] - rows[0]["t_s"]
    assert dt == pytest.approx(0.04)


def test_waypoints_reached_in_order_within_5_m(flown):
    name, rows, summary = flown
    wps = summary["waypoints"]
    assert [w["reached"] for w in wps] == [True] * 4
    times = [w["time_s"] for w in wps]
    assert times == sorted(times)
    for w in wps:
        assert w["closest_approach_m"] <= 2.0, w  # the bar is 5 m; we aim for 2 m
    # recompute the closest approaches from the trajectory itself
    for w in wps:
        active = [r for r in rows if int(r["wp_index"]) == w["index"]]
        d = min(math.dist((r["north_m"], r["east_m"], r["alt_m"]), (w["north_m"], w["east_m"], w["alt_m"]))
                for r in active)  # fmt: skip
        assert d == pytest.approx(w["closest_approach_m"])
    # wp_index never goes backwards
    idx = [int(r["wp_index"]) for r in rows]
    assert idx == sorted(idx)


def test_limits_speed_and_clearance(flown):
    name, rows, summary = flown
    af = summary["airframe"]
    for r in rows:
        assert af["bank_min_rad"] - 1e-9 <= r["bank_rad"] <= af["bank_max_rad"] + 1e-9
        assert af["gamma_min_rad"] - 1e-9 <= r["gamma_rad"] <= af["gamma_max_rad"] + 1e-9
        assert af["thrust_min_n"] - 1e-9 <= r["thrust_n"] <= af["thrust_max_n"] + 1e-9
        assert af["bank_min_rad"] <= r["bank_cmd_rad"] <= af["bank_max_rad"]
        assert af["gamma_min_rad"] <= r["gamma_cmd_rad"] <= af["gamma_max_rad"]
        assert af["thrust_min_n"] <= r["thrust_cmd_n"] <= af["thrust_max_n"]
        if r["t_s"] >= 2.0:
            assert r["speed_mps"] >= 12.0
        assert r["alt_m"] >= -1e-6
    if name == "paper-figure8-hemisphere":
        # hemisphere radius 15 at the origin: clearance from its surface, recomputed here
        clear = min(math.sqrt(r["north_m"] ** 2 + r["east_m"] ** 2 + max(r["alt_m"], 0.0) ** 2) - 15.0 for r in rows)
        assert clear >= 5.0
        assert summary["obstacles"][0]["min_clearance_m"] == pytest.approx(clear)


def _trapezoid_residuals(rows, summary, wind=(0.0, 0.0, 0.0)):
    af = summary["airframe"]
    g, m = af["gravity_mps2"], af["mass_kg"]
    rho, s, cd0, k = af["air_density_kgpm3"], af["wing_area_m2"], af["cd0"], af["induced_drag_k"]

    def rates(r):
        v, gam, psi, phi, n = r["speed_mps"], r["gamma_rad"], r["heading_rad"], r["bank_rad"], r["load_factor"]
        drag = 0.5 * rho * v * v * s * cd0 + 2 * k * n * n * (m * g) ** 2 / (rho * v * v * s)  # eq. (6)
        return (
            v * math.cos(gam) * math.cos(psi) + wind[0],  # eq. (3)
            v * math.cos(gam) * math.sin(psi) + wind[1],  # eq. (4)
            v * math.sin(gam) - wind[2],  # eq. (5), z up
            g * n / v * math.sin(phi) / math.cos(gam),  # eq. (2)
            (r["thrust_n"] - drag) / m - g * math.sin(gam),  # eq. (1)
        )

    worst = [0.0] * 5
    for a, b in zip(rows, rows[1:]):
        dt = b["t_s"] - a["t_s"]
        ra, rb = rates(a), rates(b)
        deltas = (
            b["north_m"] - a["north_m"],
            b["east_m"] - a["east_m"],
            b["alt_m"] - a["alt_m"],
            wrap_pi(b["heading_rad"] - a["heading_rad"]),
            b["speed_mps"] - a["speed_mps"],
        )
        for i in range(5):
            worst[i] = max(worst[i], abs(deltas[i] - 0.5 * dt * (ra[i] + rb[i])))
    return worst


def test_trajectory_obeys_eqs_1_to_6(flown):
    _, rows, summary = flown
    for r in rows:  # the load factor column is the coordinated-flight n the plant states it uses
        assert r["load_factor"] == pytest.approx(math.cos(r["gamma_rad"]) / math.cos(r["bank_rad"]))
    worst = _trapezoid_residuals(rows, summary)
    # trapezoid over 0.04 s has error dt^3/12 * (second derivative); with turn rates <= 0.5 rad/s and
    # lag time constants >= 0.3 s that is below 1e-4 of each increment's units
    north, east, alt, heading, speed = worst
    assert max(north, east, alt) < 2e-4  # metres per step (a step moves ~0.5 m)
    assert heading < 2e-4  # radians per step
    assert speed < 2e-4  # m/s per step


def test_a_wrong_model_is_caught(flown):
    # the conformity check has teeth: with the drag of a 10 % heavier aircraft it fails
    _, rows, summary = flown
    wrong = json.loads(json.dumps(summary))
    wrong["airframe"]["mass_kg"] *= 1.1
    assert _trapezoid_residuals(rows, wrong)[4] > 1e-3


def test_summary_reports_what_the_issue_asks(flown):
    _, rows, summary = flown
    for key in (
        "airframe",
        "gains",
        "waypoints",
        "obstacles",
        "flight_time_s",
        "path_length_m",
        "speed_mps",
        "success",
    ):
        assert key in summary
    assert summary["airframe"]["stall_speed_mps"] == pytest.approx(9.8578, abs=1e-3)
    assert summary["flight_time_s"] == pytest.approx(rows[-1]["t_s"])


def test_the_plant_state_is_the_estimate_field_for_field() -> None:
    """The offline loop hands the true state to the guidance by position: the fields must line up."""
    from apf_mav.core.types import VehicleEstimate
    from sitl_plant.dynamics import PlantState

    assert PlantState._fields[:7] == VehicleEstimate._fields[1:8]
    assert VehicleEstimate._fields[8:] == ("eas2tas",)  # given by the loop: 1, or the ISA's at the altitude
