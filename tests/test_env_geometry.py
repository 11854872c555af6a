"""Dynamics, formation slots, and the city's geometric queries and generation."""

import math

import numpy as np
import pytest

from urban_uav.city import (
    Airspace,
    City,
    cast_rays,
    closest_approach_sq,
    free_path_exists,
    generate_scenario,
    point_box_distance,
    ray_fan,
    segment_hits_boxes,
)
from urban_uav.dynamics import UAVLimits, formation_slots, integrate, wrap_angle

LIMITS = UAVLimits()


def test_integrate_matches_the_model():
    pos = np.array([[100.0, 200.0, 50.0], [0.0, 0.0, 100.0]])
    speed = np.array([10.0, 17.5])
    heading = np.array([0.3, 3.0])
    action = np.array([[0.5, -1.0, 0.5], [1.0, 1.0, -2.0]])  # out-of-range actions are clipped
    accel, yaw = LIMITS.scales(1)
    p, v, psi, theta, vel = integrate(pos, speed, heading, action, accel, yaw, LIMITS, 0.5)
    assert v.tolist() == [10.25, 18.0]  # 10 + 0.5 * 1.0 * 0.5; 17.5 + 1.5 * 0.5 clipped at v_max
    assert psi[0] == pytest.approx(0.3 - 0.55 * 0.5)
    assert psi[1] == pytest.approx(wrap_angle(3.0 + 0.6 * 0.5))  # wrapped to [-pi, pi)
    assert theta.tolist() == pytest.approx([0.5 * math.pi / 6, -math.pi / 6])
    expected = pos[0] + 10.25 * 0.5 * np.array(
        [math.cos(theta[0]) * math.cos(psi[0]), math.cos(theta[0]) * math.sin(psi[0]), math.sin(theta[0])]
    )
    assert p[0] == pytest.approx(expected)
    assert np.linalg.norm(vel, axis=1) == pytest.approx(v)


def test_speed_never_negative():
    accel, yaw = LIMITS.scales(0)
    _, v, *_ = integrate(
        np.zeros((1, 3)), np.array([0.2]), np.zeros(1), np.array([[-1.0, 0, 0]]), accel[:1], yaw[:1], LIMITS, 0.5
    )
    assert v[0] == 0.0


def test_wrap_angle():
    assert wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi / 2, 0.1])) == pytest.approx(
        [-math.pi, -math.pi, -math.pi / 2, 0.1]
    )


def test_formation_slots_v_shape():
    slots = formation_slots(8, 300.0)
    assert np.linalg.norm(slots, axis=1) == pytest.approx(np.full(8, 300.0))
    assert np.all(slots[:, 0] < 0)  # all behind the leader
    assert slots[0, 1] > 0 and slots[1, 1] < 0  # behind-left, then behind-right
    assert slots[0, 0] == pytest.approx(300 * math.cos(math.radians(135)))
    gaps = np.linalg.norm(slots[:, None] - slots[None], axis=-1) + np.eye(8) * 1e9
    assert gaps.min() > 50.0  # well clear of the 30 m safety distance


def test_point_box_distance():
    box_min, box_max = np.array([[0.0, 0.0, 0.0]]), np.array([[10.0, 10.0, 10.0]])
    pts = np.array([[5.0, 5.0, 5.0], [13.0, 14.0, 5.0], [5.0, 5.0, 30.0]])
    assert point_box_distance(pts, box_min, box_max)[:, 0] == pytest.approx([0.0, 5.0, 20.0])


def test_segment_hits_box_even_when_both_ends_are_outside():
    box_min, box_max = np.array([[10.0, -5.0, 0.0]]), np.array([[12.0, 5.0, 50.0]])
    p0 = np.array([[0.0, 0.0, 20.0], [0.0, 20.0, 20.0], [0.0, 0.0, 20.0]])
    p1 = np.array([[20.0, 0.0, 20.0], [20.0, 20.0, 20.0], [9.0, 0.0, 20.0]])
    hit = segment_hits_boxes(p0, p1, box_min, box_max, np.ones((3, 1), bool))
    assert hit.tolist() == [True, False, False]
    # Candidates filter: a pair left out is never tested.
    assert not segment_hits_boxes(p0, p1, box_min, box_max, np.zeros((3, 1), bool)).any()


def test_cast_rays_buildings_floor_and_ceiling():
    az, el = ray_fan(4, (-math.pi / 6, 0.0, math.pi / 6))
    dirs = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=1)[None]
    origin = np.array([[0.0, 0.0, 100.0]])
    box_min, box_max = np.array([[50.0, -20.0, 0.0]]), np.array([[80.0, 20.0, 300.0]])
    ranges = cast_rays(origin, dirs, box_min, box_max, np.ones((1, 1), bool), 20.0, 200.0, 150.0)[0]
    r = ranges.reshape(4, 3)  # azimuth-major
    assert r[0, 1] == pytest.approx(50.0)  # straight ahead: the facade
    assert r[0, 0] == pytest.approx(50.0 / math.cos(math.pi / 6))  # tilted down, still the facade
    assert r[1, 1] == pytest.approx(150.0)  # to the left: nothing in range
    assert r[1, 0] == pytest.approx(150.0)  # floor 80 m below: 160 m along the ray, out of range
    assert r[2, 2] == pytest.approx(150.0)  # ceiling at 100 / sin(30 deg) = 200 > range
    low = cast_rays(np.array([[0.0, 0.0, 40.0]]), dirs, box_min, box_max, np.zeros((1, 1), bool), 20.0, 200.0, 150.0)[
        0
    ].reshape(4, 3)
    assert low[1, 0] == pytest.approx(20.0 / math.sin(math.pi / 6))  # the floor, 40 m below the fan
    assert np.all((ranges >= 0) & (ranges <= 150))


def test_closest_approach_catches_crossing_between_steps():
    p0 = np.array([[0.0, 0.0, 100.0], [9.0, 0.0, 100.0], [0.0, 500.0, 100.0]])
    p1 = np.array([[9.0, 0.0, 100.0], [0.0, 0.0, 100.0], [0.0, 509.0, 100.0]])  # 0 and 1 swap places
    rel1 = p1[None] - p1[:, None]
    d2 = closest_approach_sq(p0, rel1)
    assert d2[0, 1] == pytest.approx(0.0) and d2[1, 0] == pytest.approx(0.0)
    assert np.linalg.norm(p1[0] - p1[1]) == 9.0  # the end points alone would miss it
    assert d2[0, 2] > 400**2 and np.isinf(d2[0, 0])


def test_free_path_check():
    air = Airspace(1000.0, 1000.0, 20.0, 200.0)
    wall = City(np.array([[480.0, 0.0, 0.0]]), np.array([[520.0, 1000.0, 300.0]]))  # splits the area
    gap = City(np.array([[480.0, 0.0, 0.0]]), np.array([[520.0, 800.0, 300.0]]))
    start, goal = np.array([100.0, 500.0]), np.array([900.0, 500.0])
    assert not free_path_exists(wall, air, start, goal, clearance=30.0)
    assert free_path_exists(gap, air, start, goal, clearance=30.0)
    assert free_path_exists(City(np.zeros((0, 3)), np.zeros((0, 3))), air, start, goal, clearance=30.0)


def _scenario(seed, **overrides):
    kwargs = dict(
        n_buildings=20,
        footprint_range=(80.0, 250.0),
        height_range=(40.0, 300.0),
        corridor_fraction=0.5,
        start_wall_clearance=400.0,
        start_altitude=100.0,
        target_distance_range=(900.0, 1300.0),
        target_altitude_range=(60.0, 150.0),
        start_keepout=360.0,
        target_keepout=110.0,
        path_clearance=30.0,
        street_width=60.0,
    )
    kwargs.update(overrides)
    return generate_scenario(np.random.default_rng(seed), Airspace(), **kwargs)


@pytest.mark.parametrize("seed", range(8))
def test_generated_scenarios_respect_the_rules(seed):
    sc = _scenario(seed)
    lo, hi = sc.city.box_min, sc.city.box_max
    side = hi[:, :2] - lo[:, :2]
    assert np.all((side >= 80.0) & (side <= 250.0))
    assert np.all((hi[:, 2] >= 40.0) & (hi[:, 2] <= 300.0)) and np.all(lo[:, 2] == 0.0)
    assert np.all(lo[:, :2] >= 0.0) and np.all(hi[:, :2] <= 2000.0)
    corner_dist = np.minimum(sc.start[:2], 2000.0 - sc.start[:2])
    assert np.all(corner_dist >= 400.0) and np.all(corner_dist <= 550.0)
    d = np.linalg.norm(sc.target[:2] - sc.start[:2])
    assert 900.0 <= d <= 1300.0 and 60.0 <= sc.target[2] <= 150.0
    assert sc.heading == pytest.approx(math.atan2(*(sc.target[1::-1] - sc.start[1::-1])))
    # Keep-out zones and streets.
    assert point_box_distance(sc.start[None], lo, hi).min() >= 360.0 - 1e-6
    assert point_box_distance(sc.target[None], lo, hi).min() >= 110.0 - 1e-6
    for i in range(len(lo)):
        for j in range(i):
            sep = np.maximum(np.maximum(lo[j, :2] - hi[i, :2], lo[i, :2] - hi[j, :2]), 0.0)
            assert np.linalg.norm(sep) >= 60.0
    assert free_path_exists(sc.city, Airspace(), sc.start, sc.target, 30.0)


def test_buildings_are_in_the_way():
    # The corridor buildings make the straight route blocked in most cities.
    blocked = 0
    for seed in range(20):
        sc = _scenario(seed)
        inflated = (sc.city.box_min - 30.0, sc.city.box_max + 30.0)
        blocked += segment_hits_boxes(
            sc.start[None], sc.target[None], *inflated, np.ones((1, sc.city.n_buildings), bool)
        )[0]
    assert blocked >= 14


def test_impossible_city_raises():
    with pytest.raises(ValueError, match="n_buildings"):
        _scenario(0, n_buildings=150, footprint_range=(240.0, 250.0))
