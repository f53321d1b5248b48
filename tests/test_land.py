"""Land is an obstacle: a primitive with a sample point on land is invalid, in the library, in
both searches (which agree), in every planner's choice and in a mission; a world without land
is as before."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from helpers import decision_state, make_planner
from stmcts import mission
from stmcts.components import ConfigError
from stmcts.config import Config, EnvConfig, MissionConfig
from stmcts.io import tables
from stmcts.mission import MissionError, relocate, run_mission
from stmcts.planners import Backup, PlannerContext, View, search
from stmcts.planners.core import search as compiled
from stmcts.planners.greedy import Greedy
from stmcts.planners.lawnmower import Lawnmower
from stmcts.planners.mpts import MPTS
from stmcts.planners.pareto import ParetoMCTS
from stmcts.planners.uct import UCT
from stmcts.primitives import PrimitiveLibrary
from stmcts.world.currents import RotatingUniformCurrent
from stmcts.world.fields import CALIBRATED_VARIANCE
from stmcts.world.grid import Grid
from stmcts.world.land import Land, land_of

LO, HI = -75.0, 75.0
TIMING = ["plan_seconds"]


def disks(grid, rng, n=12):
    """Land of `n` random disks (radii 2-12 m) on grid."""
    gx, gy = np.meshgrid(grid.axis, grid.axis)
    cells = np.zeros(grid.shape, dtype=bool)
    for (cx, cy), r in zip(rng.uniform(LO, HI, (n, 2)), rng.uniform(2.0, 12.0, n), strict=True):
        cells |= np.hypot(gx - cx, gy - cy) <= r
    return Land(grid, cells)


def wall_ahead(grid, pose, near=1.5, far=4.0, half_length=12.0):
    """Land across the robot's way: the cells from `near` to `far` m ahead of pose and up to
    `half_length` m to either side."""
    gx, gy = np.meshgrid(grid.axis, grid.axis)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    ahead, side = (gx - pose[0]) * c + (gy - pose[1]) * s, -(gx - pose[0]) * s + (gy - pose[1]) * c
    return Land(grid, (ahead >= near) & (ahead <= far) & (np.abs(side) <= half_length))


def on_land(land, xy):
    """(n,) bool, point by point: the cell whose centre is nearest is land (the field's edge
    cells for points beyond it), found by distance, not by rounding."""
    axis = land.grid.axis
    return np.array([land.cells[np.argmin(np.abs(axis - y)), np.argmin(np.abs(axis - x))] for x, y in xy], dtype=bool)


def brute_valid(lib, pose, land):
    """(K,) bool: each primitive's sample points, one by one, inside the field and off land."""
    out = []
    for k in range(lib.size):
        X = lib.place_points(pose, k)
        out.append(bool(np.all((X >= LO) & (X <= HI)) and not on_land(land, X).any()))
    return np.array(out)


@pytest.mark.parametrize("spacing", [1.0, 2.5])
def test_validity_is_the_point_by_point_check(spacing):
    rng = np.random.default_rng(0)
    lib = PrimitiveLibrary.build()
    land = disks(Grid(LO, HI, spacing), rng)
    poses = np.column_stack([rng.uniform(LO - 1, HI + 1, (400, 2)), rng.uniform(-np.pi, np.pi, 400)])
    some_cut = 0
    for pose in poses:
        v = lib.valid(pose, LO, HI, land)
        np.testing.assert_array_equal(v, brute_valid(lib, pose, land))
        some_cut += bool(v.any() and not v.all() and lib.valid(pose, LO, HI).all())
        assert not lib.all_inside(pose, LO, HI, land) or v.all()
    assert some_cut > 10  # poses where land, not the edge, rules some primitives out


@pytest.mark.parametrize("spacing", [1.0, 2.5])
def test_the_fast_path_is_sufficient_at_the_closest_it_applies(spacing):
    """all_inside holds only where every primitive certainly stays off land: poses anywhere in the
    cells whose clearance is just above the threshold, in every heading."""
    rng = np.random.default_rng(1)
    lib = PrimitiveLibrary.build()
    grid = Grid(LO, HI, spacing)
    land = disks(grid, rng, n=6)
    threshold = lib.land_clearance(land)
    iy, ix = np.nonzero((land.clearance > threshold) & (land.clearance <= threshold + 1.5 * spacing))
    pick = rng.choice(iy.size, 300)
    xy = grid.axis[np.column_stack([ix[pick], iy[pick]])] + rng.uniform(-0.5, 0.5, (300, 2)) * spacing
    fast = 0
    for (x, y), th in zip(xy, rng.uniform(-np.pi, np.pi, 300), strict=True):
        pose = np.array([x, y, th])
        if lib.all_inside(pose, LO, HI, land):
            fast += 1
            assert brute_valid(lib, pose, land).all()
    assert fast > 100
    iy, ix = np.nonzero(land.clearance <= threshold)  # and never closer
    xy = grid.axis[np.column_stack([ix, iy])] + rng.uniform(-0.49, 0.49, (ix.size, 2)) * spacing
    assert not any(lib.all_inside(np.array([x, y, 0.0]), LO, HI, land) for x, y in xy)


def test_no_land_and_open_water_are_the_old_validity():
    rng = np.random.default_rng(2)
    lib = PrimitiveLibrary.build()
    water = Land(Grid(), np.zeros(Grid().shape, dtype=bool))
    for pose in np.column_stack([rng.uniform(LO - 3, HI + 3, (300, 2)), rng.uniform(-np.pi, np.pi, 300)]):
        old = lib.valid(pose, LO, HI)
        np.testing.assert_array_equal(lib.valid(pose, LO, HI, None), old)
        np.testing.assert_array_equal(lib.valid(pose, LO, HI, water), old)
        assert lib.all_inside(pose, LO, HI, water) == lib.all_inside(pose, LO, HI)


def _planner(kind, seed, land_at, **changes):
    """The planner of test_core's decision of `seed`, with the land land_at(pose) there."""
    cfg, lib, gp, pose, fc = decision_state(kind, seed)
    if kind == "pareto":
        changes.setdefault("scale_floor", 2.0)
    planner = make_planner(cfg, lib, fc, **changes)
    planner.reset(dataclasses.replace(planner.ctx, land=land_at(pose)))
    return planner, gp, pose


@pytest.mark.parametrize("kind", ["uct", "pareto", "mpts"])
@pytest.mark.parametrize("changes", [{}, dict(rollout_depth=4), dict(backup=Backup.horizon, horizon=5)])
def test_the_compiled_search_makes_the_reference_decisions_with_land(kind, changes):
    for seed in range(3):
        planner, gp, pose = _planner(kind, seed, lambda p: wall_ahead(Grid(), p), **changes)
        land = planner.ctx.land
        problem = planner.problem(View(gp, pose, 0, 2))
        params = planner.search_params()
        a = search(problem, problem.root(pose), params, np.random.default_rng(seed))
        b = compiled(problem, pose, params, np.random.default_rng(seed))
        assert (a.action, a.front_size, a.nodes, a.max_depth) == (b.action, b.front_size, b.nodes, b.max_depth), seed
        np.testing.assert_array_equal(a.child_visits, b.child_visits)
        np.testing.assert_allclose(a.child_means, b.child_means, rtol=1e-10, atol=1e-300)
        valid = brute_valid(planner.ctx.library, pose, land)
        assert valid.any() and not valid.all()  # the wall rules out some primitives at the root
        assert valid[b.action] and (b.child_visits[~valid] == 0).all()


def test_the_compiled_search_at_the_field_edge_with_land():
    pose = np.array([73.0, -73.5, -0.8])  # facing out of a corner, and land beside it
    for kind in ("uct", "mpts"):
        planner, gp, _ = _planner(kind, 0, lambda p: wall_ahead(Grid(), np.array([73.0, -73.5, 2.4]), 1.0, 3.0))
        problem = planner.problem(View(gp, pose, 0, 2))
        a = search(problem, problem.root(pose), planner.search_params(), np.random.default_rng(0))
        b = compiled(problem, pose, planner.search_params(), np.random.default_rng(0))
        assert (a.action, a.nodes, a.max_depth) == (b.action, b.nodes, b.max_depth)
        np.testing.assert_array_equal(a.child_visits, b.child_visits)
        lib, land = planner.ctx.library, planner.ctx.land
        assert (brute_valid(lib, pose, land) < lib.valid(pose, LO, HI)).any()  # land rules some out


@pytest.mark.parametrize("kind", ["uct", "mpts"])
def test_open_water_makes_the_decisions_of_no_land(kind):
    """A Land with no land cell takes the land code paths (look-ups, the fast path's clearance)
    and must decide exactly as land=None and as a context without the field."""
    water = Land(Grid(), np.zeros(Grid().shape, dtype=bool))
    for seed, edge in ((0, False), (1, True)):
        out = {"python": [], "compiled": []}
        for land in ("absent", None, water):
            cfg, lib, gp, pose, fc = decision_state(kind, seed)
            pose = np.array([73.0, -73.5, -0.8]) if edge else pose
            planner = make_planner(cfg, lib, fc)
            if land != "absent":
                planner.reset(PlannerContext(lib, Grid(), (LO, HI), fc, fc.truth, cfg.sensor.noise_std, 60, 5, land))
            problem = planner.problem(View(gp, pose, 0, 2))
            params = planner.search_params()
            out["python"].append(search(problem, problem.root(pose), params, np.random.default_rng(seed)))
            out["compiled"].append(compiled(problem, pose, params, np.random.default_rng(seed)))
        for first, *others in out.values():
            for other in others:  # bit for bit
                assert (first.action, first.nodes, first.max_depth) == (other.action, other.nodes, other.max_depth)
                for name in ("child_visits", "child_means", "child_rewards"):
                    np.testing.assert_array_equal(getattr(first, name), getattr(other, name))


# ---------------------------------------------------------------------------------------------
# Missions
# ---------------------------------------------------------------------------------------------


def coast(cells):
    """The paper's current, in a world whose land is `cells` (a (ny, nx) bool on the grid, or
    None: the land() hook returns None)."""

    class Coast(RotatingUniformCurrent):
        def land(self, grid):
            return None if cells is None else Land(grid, cells)

    return Coast()


def bay():
    """Land all round a bay x in (-45, -15), y < -28 m that holds the robot's start (-20, -40)
    and the hotspot's (BAY_HOTSPOT, 4 m off the east shore): the shore 5 m east of the robot,
    12 m north, 25 m west."""
    gx, gy = np.meshgrid(Grid().axis, Grid().axis)
    return ~((gx > -45) & (gx < -15) & (gy < -28))


BAY_HOTSPOT = [-19.0, -55.0]


def short(planner, steps=3):
    """A short mission of the paper's world, the hotspot starting at BAY_HOTSPOT (over water in
    the bay: a hotspot may not start on land)."""
    field = {"_target_": "stmcts.world.fields.GaussianHotspots",
             "hotspots": [{"mean": BAY_HOTSPOT, "variance": CALIBRATED_VARIANCE}]}
    return Config(seed=3, env=EnvConfig(field=field), mission=MissionConfig(steps=steps, actions_per_step=5), planner=planner)


@pytest.mark.parametrize("planner", [UCT(iterations=30), ParetoMCTS(iterations=30), MPTS(iterations=30), Greedy(),
                                     Lawnmower()], ids=lambda p: p.name)
def test_no_planner_crosses_land(monkeypatch, planner):
    cells = bay()
    monkeypatch.setattr(mission, "build_current", lambda cfg: coast(cells))
    t = tables(run_mission(short(planner, steps=4)))
    land = Land(Grid(), cells)
    samples = t["samples"][["x", "y"]].to_numpy()
    assert samples.shape[0] > 0 and not on_land(land, samples).any()
    assert met_land(t, land)


def met_land(t, land):
    """Whether, at some pose of a mission's trajectory, land alone rules a primitive out."""
    lib = mission.make_library(Config())
    poses = t["trajectory"][["x", "y", "heading"]].to_numpy()
    return any(lib.valid(p, LO, HI).all() and not lib.valid(p, LO, HI, land).all() for p in poses)


def test_with_land_the_compiled_and_the_python_missions_agree(monkeypatch):
    monkeypatch.setattr(mission, "build_current", lambda cfg: coast(bay()))
    a, b = (tables(run_mission(short(MPTS(iterations=30, core=core)))) for core in ("python", "compiled"))
    pd.testing.assert_frame_equal(a["trajectory"], b["trajectory"], rtol=1e-10)
    assert met_land(b, Land(Grid(), bay()))


def test_a_world_without_land_runs_the_mission_of_before(monkeypatch):
    """A current whose land() is None, or a Land with no land cell, is no land at all."""
    before = tables(run_mission(short(MPTS(iterations=30), steps=2)))
    for cells in (None, np.zeros(Grid().shape, dtype=bool)):
        monkeypatch.setattr(mission, "build_current", lambda cfg, c=cells: coast(c))
        after = tables(run_mission(short(MPTS(iterations=30), steps=2)))
        for name in ("trajectory", "samples"):
            pd.testing.assert_frame_equal(before[name], after[name])
        pd.testing.assert_frame_equal(before["metrics"].drop(columns=TIMING), after["metrics"].drop(columns=TIMING))


def test_a_start_on_land_is_an_error_naming_robot_start(monkeypatch):
    cells = np.zeros(Grid().shape, dtype=bool)
    cells[30:40, 50:60] = True  # x in [-25, -16], y in [-45, -36]: the start (-20, -40)
    monkeypatch.setattr(mission, "build_current", lambda cfg: coast(cells))
    needle = r"robot\.start=\[-20\.0, -40\.0\] is not allowed: a start over water \(this one is on land\)"
    with pytest.raises(ConfigError, match=needle):
        run_mission(short(UCT(iterations=5), steps=1))


def test_land_of_reads_the_current_s_hook():
    grid = Grid()
    assert land_of(RotatingUniformCurrent(), grid) is None
    assert land_of(coast(np.zeros(grid.shape, dtype=bool)), grid) is None
    land = land_of(coast(bay()), grid)
    assert isinstance(land, Land) and land.cells.sum() == bay().sum()

    class Bad(RotatingUniformCurrent):
        def land(self, grid):
            return np.zeros(grid.shape, dtype=bool)

    with pytest.raises(TypeError, match=r"land\(\) returned a ndarray"):
        land_of(Bad(), grid)


def test_relocation_avoids_land():
    pose, centre = np.array([-20.0, -40.0, 1.0]), np.array([0.0, -50.0])
    plain = relocate(pose, centre, 40.0, LO, HI, 2.5)
    gx, gy = np.meshgrid(Grid().axis, Grid().axis)
    land = Land(Grid(), np.hypot(gx - plain[0], gy - plain[1]) <= 10.0)  # an island where it would land
    moved = relocate(pose, centre, 40.0, LO, HI, 2.5, land)
    assert np.hypot(*(moved[:2] - centre)) == pytest.approx(40.0)
    assert np.hypot(*(moved[:2] - plain[:2])) > 10.0 and land.clearance[land.index(moved[:2])] > 2.5
    land_everywhere = Land(Grid(), np.hypot(gx - centre[0], gy - centre[1]) >= 30.0)
    with pytest.raises(MissionError, match="clear of land"):
        relocate(pose, centre, 40.0, LO, HI, 2.5, land_everywhere)
