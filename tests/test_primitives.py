import math

import numpy as np
import pytest

from stmcts.primitives import PrimitiveLibrary, endpoint_angles


def test_default_library_matches_the_paper():
    lib = PrimitiveLibrary.build()
    assert lib.size == 11
    lengths = np.array([p.length for p in lib.paths])
    assert np.all((lengths >= 2.5 - 1e-9) & (lengths <= 3.2))  # "each of which is 2.5 m long"
    ang = endpoint_angles(11, 16)
    # endpoints evenly divide the circle; those behind are dropped; radial headings
    np.testing.assert_allclose(np.diff(ang), 2 * math.pi / 16)
    assert np.all(np.abs(ang) < math.pi / 2 + math.pi / 8 + 1e-9)
    ends = lib.ends
    np.testing.assert_allclose(np.hypot(ends[:, 0], ends[:, 1]), 2.5, atol=1e-9)
    np.testing.assert_allclose(ends[:, 2], ang, atol=1e-9)
    # symmetric fan
    np.testing.assert_allclose(ends[::-1, 1], -ends[:, 1], atol=1e-9)


def test_samples_are_spaced_and_exclude_the_start():
    lib = PrimitiveLibrary.build(sample_spacing=0.5)
    for k, p in enumerate(lib.paths):
        pts = lib.points[k, : lib.counts[k]]
        assert lib.counts[k] == math.ceil(p.length / 0.5 - 1e-9)
        # the first sample is 0.5 m of arc from the start: its chord lies between that of a
        # full-curvature arc, 2r sin(s / 2r), and the straight-line 0.5 m
        chord = np.hypot(*pts[0])
        assert 2 * 0.5 * math.sin(0.5 / (2 * 0.5)) - 1e-9 <= chord <= 0.5 + 1e-9
        np.testing.assert_allclose(pts[-1], lib.ends[k, :2], atol=1e-9)


def test_placement_is_a_rigid_motion():
    lib = PrimitiveLibrary.build()
    pose = np.array([10.0, -3.0, 2.1])
    c, s = math.cos(2.1), math.sin(2.1)
    for k in range(lib.size):
        world = lib.place_points(pose, k)
        local = lib.points[k, : lib.counts[k]]
        ref = np.column_stack([10 + c * local[:, 0] - s * local[:, 1], -3 + s * local[:, 0] + c * local[:, 1]])
        np.testing.assert_allclose(world, ref, atol=1e-12)
        end = lib.end_pose(pose, k)
        # the placed Dubins path, re-sampled from the world pose, ends at the same place
        np.testing.assert_allclose(end[:2], ref[-1], atol=1e-9)


def test_validity_keeps_the_robot_inside_the_field():
    lib = PrimitiveLibrary.build()
    assert lib.valid(np.array([0.0, 0.0, 0.0]), -75, 75).all()
    corner = np.array([74.5, 74.5, math.pi / 4])  # facing out of the corner
    assert not lib.valid(corner, -75, 75).any()
    edge = np.array([74.0, 0.0, math.pi / 2])  # along the east edge: right turns leave
    v = lib.valid(edge, -75, 75)
    assert v.any() and not v.all()
    for k in np.flatnonzero(v):
        assert np.all(np.abs(lib.place_points(edge, k)) <= 75)


def test_all_inside_is_a_sufficient_condition_and_tight():
    lib = PrimitiveLibrary.build()
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-80, 80, (4000, 2)), rng.uniform(-math.pi, math.pi, 4000)])
    hits = 0
    for pose in poses:
        if lib.all_inside(pose, -75, 75):
            hits += 1
            assert lib.valid(pose, -75, 75).all()
    assert hits > 3000
    # just over `reach` from the edge, some heading puts the farthest point on the edge
    r = lib.reach + 2e-9
    k, m = np.unravel_index(np.argmax(np.hypot(lib.points[..., 0], lib.points[..., 1])), lib.counts.shape + (lib.points.shape[1],))
    bearing = math.atan2(lib.points[k, m, 1], lib.points[k, m, 0])
    pose = np.array([75 - r, 0.0, -bearing])  # the farthest point straight east
    assert lib.all_inside(pose, -75, 75)
    assert lib.place_points(pose, k)[:, 0].max() == pytest.approx(75.0, abs=3e-9)
    assert not lib.all_inside(pose + [1e-6, 0, 0], -75, 75)


@pytest.mark.parametrize("count,divisions", [(0, 16), (16, 16)])
def test_bad_counts_are_rejected(count, divisions):
    with pytest.raises(ValueError, match="primitives.count"):
        endpoint_angles(count, divisions)
