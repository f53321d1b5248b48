import numpy as np
import pytest

from stmcts.world.currents import RotatingUniformCurrent, VortexCurrent
from stmcts.world.fields import CALIBRATED_VARIANCE, GaussianHotspots, hotspot_density
from stmcts.world.grid import Bilinear, Grid, bilinear, rmse


def test_zero_estimate_rmse_matches_paper():
    """Sec. V-B: an all-zero estimate has RMSE 0.000255 on the 1 m grid."""
    grid = Grid()
    f = GaussianHotspots()
    truth = f.density(f.initial(), grid.points())
    assert grid.shape == (151, 151)
    assert rmse(np.zeros_like(truth), truth) == pytest.approx(2.55e-4, rel=1e-4)
    np.testing.assert_array_equal(truth, hotspot_density(grid.points(), np.array([0.0, -50.0]), CALIBRATED_VARIANCE))


def test_hotspot_is_a_normalised_density():
    g = Grid(-40, 40, 0.25)
    f = hotspot_density(g.points(), np.array([1.0, -2.0]), 20.0)
    assert f.sum() * 0.25**2 == pytest.approx(1.0, rel=1e-6)
    assert f.max() == pytest.approx(1 / (2 * np.pi * 20.0), rel=1e-3)


def test_anisotropic_hotspots_against_scipy_and_their_masses():
    from scipy.stats import multivariate_normal

    cov = [[75.0, 26.0], [26.0, 45.0]]
    f = GaussianHotspots([{"mean": [0.0, -10.0], "variance": 30.0}, {"mean": [5.0, 20.0], "cov": cov, "amplitude": 0.6}])
    g = Grid(-80, 80, 0.5)
    d = f.density(f.initial(), g.points())
    ref = multivariate_normal([0, -10], 30.0 * np.eye(2)).pdf(g.points()) + 0.6 * multivariate_normal([5, 20], cov).pdf(g.points())
    np.testing.assert_allclose(d, ref, rtol=1e-12, atol=1e-300)
    assert d.sum() * 0.25 == pytest.approx(1.6, rel=1e-6)


def test_diffusing_hotspot_spreads_linearly_and_keeps_its_mass():
    f = GaussianHotspots(diffusion=0.9)
    g = Grid(-150, 150, 0.5)
    state = f.initial()
    for t in range(40):
        state = f.advance(state, RotatingUniformCurrent(0.0), t)
    d = f.density(state, g.points())
    assert d.sum() * 0.25 == pytest.approx(1.0, rel=1e-6)
    # the variance is Σ0 + D t in each axis
    w = d / d.sum()
    var_x = w @ (g.points()[:, 0] - w @ g.points()[:, 0]) ** 2
    assert var_x == pytest.approx(CALIBRATED_VARIANCE + 0.9 * 40, rel=1e-4)


def test_each_hotspot_moves_with_the_current_at_its_own_centre():
    f = GaussianHotspots([{"mean": [50.0, 0.0], "variance": 30.0}, {"mean": [0.0, 20.0], "variance": 30.0}])
    v = VortexCurrent(period=60.0)
    s1 = f.advance(f.initial(), v, 0)
    np.testing.assert_allclose(s1.centres, f.initial().centres + v(0, f.initial().centres))
    assert s1.t == 1 and not np.allclose(s1.centres[0] - f.initial().centres[0], s1.centres[1] - f.initial().centres[1])


@pytest.mark.parametrize("bad, needle", [
    ({"hotspots": []}, "hotspots=[] is not allowed"),
    ({"hotspots": [{"mean": [0, 0]}]}, "give either variance"),
    ({"hotspots": [{"mean": [0, 0], "cov": [[1, 2], [2, 1]]}]}, "positive definite"),
    ({"hotspots": [{"mean": [0], "variance": 1}]}, "hotspots.0.mean"),
    ({"hotspots": [{"mean": [0, 0], "variance": 1, "colour": 2}]}, "hotspots.0.colour: unknown key"),
    ({"diffusion": -1.0}, "diffusion=-1.0"),
])
def test_bad_hotspots_name_the_key(bad, needle):
    from stmcts.components import ConfigError

    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        GaussianHotspots(**bad)


def test_hotspot_makes_one_lap_in_60_steps():
    cur = RotatingUniformCurrent(5.0, 60)
    f = GaussianHotspots()
    state = f.initial()
    path = [state.centres[0]]
    for t in range(60):
        state = f.advance(state, cur, t)
        path.append(state.centres[0])
    path = np.array(path)
    np.testing.assert_allclose(path[-1], [0.0, -50.0], atol=1e-9)
    # a regular 60-gon of side 5: circumradius 5 / (2 sin(pi/60)) ≈ 47.8 m
    centre = path[:-1].mean(axis=0)
    radius = np.linalg.norm(path[:-1] - centre, axis=1)
    np.testing.assert_allclose(radius, 5 / (2 * np.sin(np.pi / 60)), rtol=1e-9)


def test_current_shape_and_spatially_varying_field():
    xy = np.random.default_rng(0).uniform(-50, 50, (7, 2))
    assert RotatingUniformCurrent()(3, xy).shape == (7, 2)
    v = VortexCurrent()(0, xy)
    assert v.shape == (7, 2)
    np.testing.assert_allclose(np.sum(v * xy, axis=1), 0, atol=1e-9)  # tangential
    assert not np.allclose(v[0], v[1])


def test_bilinear_exact_on_linear_fields_and_nodes():
    g = Grid(-5, 5, 0.5)
    P = g.points()
    field = (2.0 * P[:, 0] - 3.0 * P[:, 1] + 1.0).reshape(g.shape)
    q = np.random.default_rng(1).uniform(-5, 5, (100, 2))
    np.testing.assert_allclose(bilinear(field, g, q), 2 * q[:, 0] - 3 * q[:, 1] + 1, atol=1e-12)
    np.testing.assert_allclose(bilinear(field, g, P), field.ravel(), atol=1e-12)


def test_bilinear_matches_scipy_with_edge_clamping():
    from scipy.interpolate import RegularGridInterpolator

    g = Grid(-5, 5, 0.5)
    rng = np.random.default_rng(2)
    field = rng.standard_normal(g.shape)  # not linear: exercises the cross term
    ref = RegularGridInterpolator((g.axis, g.axis), field.T, method="linear")  # field is [iy, ix]
    q = rng.uniform(-7, 7, (300, 2))  # some outside the grid: clamped to the nearest edge
    q[:4] = [[-5, -5], [5, 5], [5, -5], [0.25, 5]]  # corners and the last row
    expected = ref(np.clip(q, -5, 5))
    np.testing.assert_allclose(bilinear(field, g, q), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bilinear(field, g, q.reshape(30, 10, 2)), expected.reshape(30, 10), rtol=1e-12, atol=1e-12)
    table = Bilinear(field, g)
    for chunk in np.split(q, 50):  # the search's mean over a primitive's points
        assert table.mean(chunk) == pytest.approx(np.mean(ref(np.clip(chunk, -5, 5))), rel=1e-12, abs=1e-12)
    # a bilinear field xy is reproduced exactly between nodes
    P = g.points()
    xy = (P[:, 0] * P[:, 1]).reshape(g.shape)
    pts = rng.uniform(-5, 5, (7, 2))
    assert Bilinear(xy, g).mean(pts) == pytest.approx(np.mean(pts[:, 0] * pts[:, 1]), abs=1e-12)
