"""The road rig's height table (``model/vehicle/road.toml`` [table]): the not-a-knot cubic spline
through the heights, held beyond the grid, checked against SciPy's own spline and, through the
whole plant, against the translation invariance of the static equilibrium."""

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from h2plant.vehicle.forces import RoadTable, road_height, road_height_slope

START, SPACING, POINTS = 0.0, 0.5, 64  # the grid of model/vehicle/road.toml
FLAT = ca.DM([0.0, 4.0, 3.0, 1.0, 0.1])  # bump height 0: the table alone


@pytest.fixture(scope="module")
def table():
    return RoadTable(START, SPACING, POINTS)


def _functions(table, heights, rp=FLAT):
    x = ca.SX.sym("x")
    c = ca.SX(table.coefficients(ca.DM(heights)))
    h, hx = road_height_slope(x, rp, c, table)
    return ca.Function("f", [x], [h, hx, road_height(x, rp, c, table)])


@pytest.mark.parametrize("seed", [0, 1])
def test_table_is_the_not_a_knot_spline_held_beyond_the_grid(table, seed):
    grid = START + SPACING * np.arange(POINTS)
    heights = np.random.default_rng(seed).normal(scale=0.02, size=POINTS)  # a rough road [m]
    ref = CubicSpline(grid, heights, bc_type="not-a-knot")
    f = _functions(table, heights)
    xq = np.concatenate([np.linspace(-3.0, grid[-1] + 3.0, 2001), grid])  # knots included
    got = np.array([[float(v) for v in f(x)] for x in xq])
    inside = (xq >= grid[0]) & (xq <= grid[-1])  # at the ends the one-sided slope
    h_ref = ref(np.clip(xq, grid[0], grid[-1]))
    hx_ref = np.where(inside, ref(xq, 1), 0.0)
    assert np.abs(got[:, 0] - h_ref).max() < 1e-15 + 1e-13 * np.abs(heights).max()
    assert np.abs(got[:, 2] - h_ref).max() < 1e-15 + 1e-13 * np.abs(heights).max()
    assert np.abs(got[:, 1] - hx_ref).max() < 1e-13 * np.abs(ref(grid, 1)).max()
    # through the heights exactly, and the end heights held
    at_knots = got[-POINTS:, 0]
    assert np.abs(at_knots - heights).max() < 1e-15
    assert got[0, 0] == pytest.approx(heights[0], abs=1e-16)
    assert got[2000, 0] == pytest.approx(heights[-1], abs=1e-16)


def test_table_is_c2_across_its_knots(table):
    """Second derivative (by central differences of the slope) continuous at interior knots,
    third derivative not (a cubic spline, not a single polynomial)."""
    grid = START + SPACING * np.arange(POINTS)
    heights = np.random.default_rng(2).normal(scale=0.02, size=POINTS)
    f = _functions(table, heights)
    d = 1e-5
    for xk in grid[3:-3:7]:
        left = (float(f(xk - d)[1]) - float(f(xk - 2 * d)[1])) / d
        right = (float(f(xk + 2 * d)[1]) - float(f(xk + d)[1])) / d
        assert right == pytest.approx(left, abs=1e-3 * max(abs(left), 1e-2))


def test_table_adds_to_the_bump(table):
    """Bump and table superpose: the bump's own height and slope plus the table's."""
    grid = START + SPACING * np.arange(POINTS)
    heights = np.sin(grid / 3.0) * 0.01
    bump = ca.DM([0.1, 4.0, 3.0, 1.0, 0.1])
    with_bump, table_only = _functions(table, heights, bump), _functions(table, heights)
    bump_only = _functions(table, np.zeros(POINTS), bump)
    for x in (3.5, 4.05, 5.2, 6.9, 7.3):
        for k in (0, 1):
            total = float(with_bump(x)[k])
            parts = float(table_only(x)[k]) + float(bump_only(x)[k])
            assert total == pytest.approx(parts, abs=1e-15)


def test_table_refuses_too_few_points():
    with pytest.raises(ValueError, match="points = 3, expected at least 4"):
        RoadTable(0.0, 1.0, 3)


def test_uniform_table_raises_the_car_by_its_height():
    """A table of equal heights is the flat road moved up: the static equilibrium of the whole
    plant (car, tyres, hydraulics) moves up by that height, every other state unchanged."""
    from h2plant.plant import VARIANTS
    from h2plant.reference import parameter_vector

    spec = VARIANTS["H2Road"]()
    u = np.array([v.start for v in spec.inputs])
    names = [v.name for v in spec.states]
    lift = 0.05  # [m]
    raised = {f"road.table_h[{k}]": lift for k in range(POINTS)}
    x_flat = np.asarray(spec.init(u, parameter_vector(spec, {}))[0], dtype=float).ravel()
    x_up = np.asarray(spec.init(u, parameter_vector(spec, raised))[0], dtype=float).ravel()
    iz = names.index("chassis_z")
    assert x_up[iz] - x_flat[iz] == pytest.approx(lift, abs=1e-9)
    rest = [i for i in range(len(names)) if i != iz]
    nominal = np.array([v.nominal for v in spec.states])[rest]
    assert np.abs((x_up[rest] - x_flat[rest]) / nominal).max() < 1e-8


@pytest.mark.parametrize("spacing", [1e-6, 0.5, 40.0])
def test_table_on_fine_and_coarse_grids(spacing):
    """The pieces' round-off cleaning is relative to each derivative order, so the heights
    survive on a micrometre grid (where the cubic coefficients are 1e18 times larger)."""
    points = 10
    table = RoadTable(-2.0 * spacing, spacing, points)
    grid = -2.0 * spacing + spacing * np.arange(points)
    heights = np.random.default_rng(4).normal(scale=0.02, size=points)
    ref = CubicSpline(grid, heights, bc_type="not-a-knot")
    f = _functions(table, heights)
    xq = np.linspace(grid[0], grid[-1], 301)
    got = np.array([[float(v) for v in f(x)] for x in xq])
    assert np.abs(got[:, 0] - ref(xq)).max() < 1e-12 * np.abs(heights).max()
    assert np.abs(got[:, 1] - ref(xq, 1)).max() < 1e-10 * np.abs(ref(grid, 1)).max()
