"""Allocation within the modules' limits: the pseudo-inverse when it fits, the null space when it
does not, attitude first when nothing fits."""

import numpy as np

from ufo_control.core.allocation import allocate, bounded_thrusts

# A five-module platform whose minimum-norm hover asks module 2 for negative thrust (a random
# platform that flipped over with clipping: random_platform --seed 1 --modules 5).
A5 = np.array([[0.74, 0.74, 0.74, 0.74, 0.74],
               [9.17, 1.82, -5.26, -5.03, 3.94],
               [1.34, 5.91, 4.34, -5.9, -4.53],
               [0.47, 0.04, -0.22, -0.45, 0.17]])
LOW, HIGH = np.zeros(5), np.full(5, 6.5)
# A 2 kg four-module platform whose hover needs 0.78 of the thrust of its busiest rotor, so
# little is left for yaw (random_platform --seed 45 --modules 4, its rigid-body A).
A4 = np.array([[0.498, 0.498, 0.498, 0.498],
               [0.197, 14.228, -1.634, -11.544],
               [-15.441, 1.522, 12.938, 0.944],
               [-1.36, 0.587, 0.126, 0.641]])


def pinv(a):
    return np.linalg.solve(a @ a.T, a).T


def test_thrusts_in_range_are_the_pseudo_inverses_bit_for_bit():
    v = np.array([9.81, 0.1, -0.2, 0.05])
    a = A5.copy()
    a[1:, :] = np.array([[10.0, 10.0, -10.0, -10.0, 0.0], [10.0, -10.0, -10.0, 10.0, 0.0],
                         [1.0, -1.0, 1.0, -1.0, 0.5]])
    u = allocate(a, pinv(a), v, LOW, HIGH)
    assert np.array_equal(u, pinv(a) @ v)


def test_the_null_space_keeps_the_wrench_when_the_pseudo_inverse_leaves_the_range():
    hover = np.array([9.81, 0.0, 0.0, 0.0])
    naive = pinv(A5) @ hover
    assert naive.min() < 0.0                       # clipping this would tip the vehicle
    u = allocate(A5, pinv(A5), hover, LOW, HIGH)
    assert np.all(u >= 0.0) and np.all(u <= 6.5)
    assert np.allclose(A5 @ u, hover, atol=1e-9)
    clipped = np.clip(naive, LOW, HIGH)
    assert np.linalg.norm(A5[1:] @ clipped) > 1.0  # what the paper's clipping would do


def test_an_impossible_wrench_keeps_roll_and_pitch_before_yaw():
    v = np.array([9.81, 0.0, 0.0, 40.0])           # far more yaw than the modules have
    u = allocate(A5, pinv(A5), v, LOW, HIGH)
    assert np.all(u >= 0.0) and np.all(u <= 6.5)
    achieved = A5 @ u
    assert abs(achieved[1]) < 1.0 and abs(achieved[2]) < 1.0
    assert achieved[3] < 40.0


def test_clip_is_the_papers_clipped_pseudo_inverse_and_ours_keeps_the_wrench():
    hover = np.array([9.81, 0.0, 0.0, 0.0])
    clipped = bounded_thrusts('clip', A5, pinv(A5), hover, LOW, HIGH)
    assert np.array_equal(clipped, np.clip(pinv(A5) @ hover, LOW, HIGH))
    assert clipped.min() == 0.0 and np.linalg.norm(A5[1:] @ clipped) > 1.0
    ours = bounded_thrusts('ours', A5, pinv(A5), hover, LOW, HIGH)
    assert np.array_equal(ours, allocate(A5, pinv(A5), hover, LOW, HIGH))
    assert np.allclose(A5 @ ours, hover, atol=1e-9)


def test_yaw_gives_way_before_the_collective_however_large_its_error():
    # a vehicle that yawed half a turn asks ~90 rad/s^2: it gets the yaw that is left, the
    # collective and the attitude are met (a least squares traded 3.5 m/s^2 of the collective)
    for yaw in (90.0, -90.0):
        v = np.array([9.81, 0.0, 0.0, yaw])
        u = allocate(A4, pinv(A4), v, np.zeros(4), np.full(4, 6.5))
        assert np.all(u >= 0.0) and np.all(u <= 6.5)
        achieved = A4 @ u
        np.testing.assert_allclose(achieved[:3], v[:3], atol=1e-6)
        assert 2.0 < abs(achieved[3]) < 90.0 and np.sign(achieved[3]) == np.sign(yaw)


def test_the_collective_gives_way_before_roll_and_pitch():
    v = np.array([30.0, 4.0, -3.0, 0.0])               # more collective than the modules have
    u = allocate(A4, pinv(A4), v, np.zeros(4), np.full(4, 6.5))
    achieved = A4 @ u
    np.testing.assert_allclose(achieved[1:3], v[1:3], atol=1e-6)
    assert 9.81 < achieved[0] < 30.0
