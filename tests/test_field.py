import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.field import (
    Obstacle,
    attraction,
    obstacle_params,
    polygon_obstacle,
    repulsion,
    resultant,
    surface_distance,
)
from apf_mav.core.gains import Gains
from apf_mav.errors import InputError

SPHERE = Obstacle("sphere", 10.0, 20.0, -30.0, 5.0, name="ball")
HEMI = Obstacle("hemisphere", 0.0, 0.0, 0.0, 15.0, name="dome")
TOWER = Obstacle("cylinder", 0.0, 0.0, 0.0, 4.0, height_m=50.0, name="tower")


def test_sphere_surface_distance_and_normal():
    d, nn, ne, nd = SPHERE.surface(10.0, 32.0, -30.0)
    assert d == pytest.approx(7.0)
    assert (nn, ne, nd) == pytest.approx((0.0, 1.0, 0.0))
    assert SPHERE.surface(10.0, 20.0, -32.0)[0] == pytest.approx(-3.0)  # inside


def test_hemisphere_uses_the_dome_not_the_centre():
    # 10 m above the top of the dome
    d, nn, ne, nd = HEMI.surface(0.0, 0.0, -25.0)
    assert d == pytest.approx(10.0)
    assert nd == pytest.approx(-1.0)
    # on the ground 20 m from the centre: 5 m from the rim
    assert HEMI.surface(20.0, 0.0, 0.0)[0] == pytest.approx(5.0)
    # below the ground plane counts as at the rim level
    assert HEMI.surface(20.0, 0.0, 3.0)[0] == pytest.approx(5.0)


def test_cylinder_side_roof_and_edge():
    assert TOWER.surface(10.0, 0.0, -20.0)[:2] == pytest.approx((6.0, 1.0))  # side wall
    d, nn, ne, nd = TOWER.surface(0.0, 2.0, -58.0)
    assert (d, nd) == pytest.approx((8.0, -1.0))  # above the roof
    d, nn, ne, nd = TOWER.surface(7.0, 0.0, -54.0)  # beside and above the roof edge: 3-4-5
    assert d == pytest.approx(5.0)
    assert (nn, nd) == pytest.approx((0.6, -0.8))
    assert TOWER.surface(1.0, 0.0, -20.0)[0] == pytest.approx(-3.0)  # inside, nearest the wall


def test_bad_obstacles_name_the_field():
    from apf_mav.errors import InputError

    with pytest.raises(InputError, match="radius_m must be positive, got 0"):
        Obstacle("sphere", 0, 0, 0, 0)
    with pytest.raises(InputError, match="height_m must be positive"):
        Obstacle("cylinder", 0, 0, 0, 3.0)
    with pytest.raises(InputError, match="shape must be"):
        Obstacle("cube", 0, 0, 0, 3.0)  # type: ignore[arg-type]


def test_attraction_eq13_and_cap():
    g = Gains(attraction_n_per_m=2.0, attraction_cap_m=0.0)
    assert attraction(g, 0, 0, 0, 3, 4, 0) == pytest.approx((6.0, 8.0, 0.0))
    capped = attraction(Gains(attraction_n_per_m=2.0, attraction_cap_m=1.0), 0, 0, 0, 30, 40, 0)
    assert capped == pytest.approx((1.2, 1.6, 0.0))


@pytest.mark.parametrize("form", ["paper", "swirl"])
def test_repulsion_zero_beyond_influence_and_decays(form: str):
    g = Gains(repulsion=form, influence_m=20.0)
    far = repulsion(g, (HEMI,), 40.0, 0.0, -1.0, 100.0, 0.0, 0.0)
    assert far == (0.0, 0.0, 0.0)
    mags = []
    for dist in (1.0, 5.0, 10.0, 19.0):
        f = repulsion(g, (HEMI,), 15.0 + dist, 0.0, 0.0, -100.0, 0.0, math.pi)
        mags.append(math.hypot(*f))
        assert f[0] > 0.0  # pushes away (north, the aircraft is north of the dome)
    assert mags == sorted(mags, reverse=True)


def test_paper_magnitude_is_exponential():
    g = Gains(repulsion="paper", repulsion_n=100.0, repulsion_decay_per_m=0.1, influence_m=50.0)
    f = repulsion(g, (SPHERE,), 10.0, 20.0 + 5.0 + 7.0, -30.0, 0.0, 0.0, 0.0)
    assert math.hypot(*f) == pytest.approx(100.0 * math.exp(-0.7))


def test_head_on_paper_form_has_no_sideways_push_and_swirl_does():
    # aircraft south of the dome flying north toward a goal straight behind it
    args = (-25.0, 0.0, -2.0, 100.0, 0.0, 0.0)
    paper = repulsion(Gains(repulsion="paper"), (HEMI,), *args)
    swirl = repulsion(Gains(repulsion="swirl", swirl=1.0), (HEMI,), *args)
    assert paper[1] == pytest.approx(0.0, abs=1e-12)
    assert abs(swirl[1]) > 0.5 * abs(swirl[0])


def test_swirl_turns_toward_the_goal_side():
    # goal ahead and slightly east of the obstacle: the tangential push goes east
    f = repulsion(Gains(), (HEMI,), -25.0, 0.0, -2.0, 100.0, 10.0, 0.0)
    assert f[1] > 0.0
    f = repulsion(Gains(), (HEMI,), -25.0, 0.0, -2.0, 100.0, -10.0, 0.0)
    assert f[1] < 0.0


@given(
    st.floats(-500, 500), st.floats(-500, 500), st.floats(-300, 50),
    st.floats(-500, 500), st.floats(-500, 500), st.floats(-math.pi, math.pi),
)  # fmt: skip
def test_resultant_is_finite_everywhere(n, e, d, gn, ge, psi):
    r, att = resultant(Gains(), (SPHERE, HEMI, TOWER), n, e, d, (gn, ge, -20.0), psi)
    assert all(math.isfinite(x) for x in r + att)


@given(st.floats(-60, 60), st.floats(-60, 60), st.floats(-80, 20),
       st.sampled_from(("sphere", "hemisphere", "cylinder")))
@settings(max_examples=400, deadline=None)
def test_the_guards_surface_distance_is_the_surfaces(n: float, e: float, d: float, shape: str) -> None:
    """surface_distance (the guard's distance-only form) equals Obstacle.surface's distance everywhere."""
    ob = Obstacle(shape, 3.0, -4.0, 0.0 if shape != "sphere" else -20.0, 10.0, 40.0 if shape == "cylinder" else 0.0)
    (param,) = obstacle_params((ob,))
    assert math.isclose(surface_distance(param, n, e, d), ob.surface(n, e, d)[0], rel_tol=1e-12, abs_tol=1e-9)


SQUARE = ((0.0, 0.0), (0.0, 10.0), (10.0, 10.0), (10.0, 0.0))
BLOCK = polygon_obstacle("prism", SQUARE, down_m=0.0, height_m=30.0, name="block")
COLUMN = polygon_obstacle("prism", SQUARE, name="fence polygon")  # unbounded above, as a fence's
YARD = polygon_obstacle("keep-in", ((0.0, 0.0), (0.0, 100.0), (100.0, 100.0), (100.0, 0.0)), name="yard")
RING = Obstacle("keep-in", 0.0, 0.0, 0.0, 100.0, name="ring")


def test_prism_side_corner_roof_and_inside():
    d, nn, ne, nd = BLOCK.surface(5.0, -3.0, -10.0)  # beside the west wall
    assert (d, nn, ne, nd) == pytest.approx((3.0, 0.0, -1.0, 0.0))
    d, nn, ne, nd = BLOCK.surface(-3.0, -4.0, -10.0)  # off the corner: 3-4-5
    assert (d, nn, ne) == pytest.approx((5.0, -0.6, -0.8))
    d, nn, ne, nd = BLOCK.surface(4.0, 5.0, -38.0)  # above the roof
    assert (d, nd) == pytest.approx((8.0, -1.0))
    d, nn, ne, nd = BLOCK.surface(2.0, 5.0, -10.0)  # inside, 2 m from the south wall
    assert (d, nn, ne) == pytest.approx((-2.0, -1.0, 0.0))
    assert BLOCK.north_m == 5.0 and BLOCK.east_m == 5.0 and BLOCK.radius_m == pytest.approx(math.sqrt(50.0))


def test_an_unbounded_prism_has_no_roof():
    assert COLUMN.height_m == math.inf
    assert COLUMN.surface(5.0, 13.0, -5000.0)[:3] == pytest.approx((3.0, 0.0, 1.0))
    (param,) = obstacle_params((COLUMN,))
    assert surface_distance(param, 5.0, 13.0, -5000.0) == pytest.approx(3.0)


def test_keep_in_distance_is_positive_inside_and_its_normal_points_inward():
    assert RING.surface(60.0, 0.0, -50.0) == pytest.approx((40.0, -1.0, 0.0, 0.0))
    assert RING.surface(0.0, -120.0, -50.0) == pytest.approx((-20.0, 0.0, 1.0, 0.0))  # outside: breached
    assert YARD.surface(10.0, 50.0, -50.0) == pytest.approx((10.0, 1.0, 0.0, 0.0))
    assert YARD.surface(50.0, 104.0, -50.0) == pytest.approx((-4.0, 0.0, -1.0, 0.0))
    # the repulsion near the wall pushes back into the area, both forms
    for form in ("swirl", "paper"):
        f = repulsion(Gains(repulsion=form), (YARD,), 95.0, 50.0, -50.0, 50.0, 50.0, 0.0)
        assert f[0] < 0.0, form
        assert repulsion(Gains(repulsion=form), (YARD,), 50.0, 50.0, -50.0, 60.0, 50.0, 0.0) == (0.0, 0.0, 0.0)


def test_paper_reference_point_of_a_wall_is_its_nearest_point():
    assert BLOCK.reference_point(5.0, -3.0, -50.0) == pytest.approx((5.0, 0.0, -30.0))
    assert RING.reference_point(60.0, 0.0, -50.0) == pytest.approx((100.0, 0.0, -50.0))
    assert YARD.reference_point(10.0, 50.0, -50.0) == pytest.approx((0.0, 50.0, -50.0))


@pytest.mark.parametrize("verts, says", [
    (((0.0, 0.0), (1.0, 1.0)), "at least 3 vertices"),
    (((0.0, 0.0), (1.0, 1.0), (2.0, 2.0)), "no area"),
    (((0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0)), "edges 0 and 2 cross"),
    (((0.0, 0.0), (math.nan, 1.0), (2.0, 0.0)), "vertex 1"),
])  # fmt: skip
def test_bad_polygons_are_one_line(verts, says):
    with pytest.raises(InputError, match=says):
        polygon_obstacle("prism", verts, name="bad")


def test_only_walls_take_vertices_and_only_columns_are_unbounded():
    with pytest.raises(InputError, match="a sphere has no vertices"):
        Obstacle("sphere", 0.0, 0.0, -10.0, 5.0, vertices=SQUARE)
    with pytest.raises(InputError, match="radius_m must be finite"):
        Obstacle("sphere", 0.0, 0.0, -10.0, math.inf)
    assert Obstacle("cylinder", 0.0, 0.0, 0.0, 5.0, math.inf).surface(0.0, 9.0, -1e6)[0] == pytest.approx(4.0)


@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-60, 10), st.floats(0.0, math.pi),
       st.sampled_from(("prism", "keep-in")))
@settings(max_examples=400, deadline=None)
def test_polygon_distance_is_a_rotated_rectangles_closed_form(n, e, d, turn, shape):
    """A 20 x 8 m rectangle turned by ``turn`` about (3, -2): its polygon distance equals the box formula
    (the guard's surface_distance too), and the normal is a unit vector."""
    c, s = math.cos(turn), math.sin(turn)
    corners = [(10.0, 4.0), (10.0, -4.0), (-10.0, -4.0), (-10.0, 4.0)]
    verts = tuple((3.0 + c * x - s * y, -2.0 + s * x + c * y) for x, y in corners)
    ob = polygon_obstacle(shape, verts, down_m=0.0, height_m=25.0)
    x = c * (n - 3.0) + s * (e + 2.0)  # the point in the rectangle's own axes
    y = -s * (n - 3.0) + c * (e + 2.0)
    qx, qy = abs(x) - 10.0, abs(y) - 4.0
    plan = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)  # signed, negative inside
    if shape == "keep-in":
        expected = -plan
    else:
        vertical = -25.0 - d if d < -25.0 else d if d > 0.0 else -min(d + 25.0, -d)
        if plan <= 0.0 and vertical <= 0.0:
            expected = max(plan, vertical)
        elif plan <= 0.0 or vertical <= 0.0:
            expected = max(plan, vertical)
        else:
            expected = math.hypot(plan, vertical)
    dist, nn, ne, nd = ob.surface(n, e, d)
    assert dist == pytest.approx(expected, abs=1e-9)
    (param,) = obstacle_params((ob,))
    assert surface_distance(param, n, e, d) == pytest.approx(expected, abs=1e-9)
    assert math.isclose(math.hypot(nn, ne, nd), 1.0, rel_tol=1e-9)
