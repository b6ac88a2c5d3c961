"""The baselines' geometry (medic.baselines) and the cloud thinning used before registration."""

import numpy as np

from medic.baselines import HingePlan, default_fixed_point, rotation_about
from medic.perception import voxel_downsample


def test_rotation_about_is_a_rotation_by_the_angle():
    r = rotation_about([1.0, 2.0, 2.0], 0.7)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.isclose(np.arccos((np.trace(r) - 1) / 2), 0.7)
    assert np.allclose(r @ np.array([1.0, 2.0, 2.0]), [1.0, 2.0, 2.0])


def test_hinge_plan_turns_the_contact_point_45_degrees_about_the_line():
    q1, q2, start = np.zeros(3), np.array([0.0, 0.03, 0.0]), np.array([0.006, 0.01, 0.004])
    plan = HingePlan(q1, q2, start, angle_deg=45.0, steps=40, sign=1.0)
    end = plan.position(40)
    a, b = start - [0, 0.01, 0], end - [0, 0.01, 0]  # components across the axis
    assert np.isclose(np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))), 45)
    assert np.isclose(end[1], start[1])
    total = sum(np.linalg.norm(plan.displacement(k)) for k in range(1, 41))
    assert np.isclose(total, np.linalg.norm(a) * np.pi / 4, rtol=1e-3)  # the arc length


def test_default_fixed_point_is_15_mm_across_the_midpoint():
    q1, q2 = np.array([0.04, 0.01, 0.015]), np.array([0.04, 0.04, 0.015])
    p = default_fixed_point(q1, q2)
    assert np.allclose(p, [0.025, 0.025, 0.015])


def test_voxel_downsample_matches_a_brute_force_per_voxel_mean():
    rng = np.random.default_rng(0)
    points = rng.random((2000, 3)) * 0.01
    points[5] = np.nan
    voxel = 0.002
    out = voxel_downsample(points, voxel)
    finite = points[np.all(np.isfinite(points), axis=1)]
    groups = {}
    keys = map(tuple, np.floor((finite - finite.min(0)) / voxel).astype(int))
    for p, key in zip(finite, keys, strict=True):
        groups.setdefault(key, []).append(p)
    expected = np.array([np.mean(groups[k], axis=0) for k in sorted(groups)])
    assert out.shape == expected.shape
    assert np.allclose(out, expected, atol=1e-15)
