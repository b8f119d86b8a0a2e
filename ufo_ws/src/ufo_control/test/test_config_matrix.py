"""Mass and CM read back from a configuration matrix built from known geometry."""

import numpy as np
import pytest

from ufo_control.core.config_matrix import ConfigMatrixError, cm_from_a_hat, mass_from_a_hat


def built(mass, inertia, rotors_from_gc, cm_from_gc, drag):
    """A of eqn.dynamicmodel2 for rotors at rotors_from_gc (N, 3) with the CM at cm_from_gc."""
    r = rotors_from_gc - cm_from_gc
    wrench = np.vstack([np.ones(len(r)), r[:, 1], -r[:, 0], drag])
    return np.vstack([wrench[0] / mass, np.linalg.solve(inertia, wrench[1:])])


def test_mass_and_cm_come_back_from_a_matrix_of_known_geometry():
    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 6))
    rotors = np.stack([0.25 * np.cos(angles), 0.25 * np.sin(angles), rng.normal(0, 0.02, 6)],
                      axis=1)
    inertia = np.diag([0.011, 0.012, 0.02]) + 0.0005
    cm = np.array([0.03, -0.02, 0.01])
    a = built(1.7, inertia, rotors, cm, np.array([0.016, -0.016] * 3))
    assert mass_from_a_hat(a) == pytest.approx(1.7)
    np.testing.assert_allclose(cm_from_a_hat(a, inertia, rotors), cm[:2], atol=1e-12)


def test_bad_shapes_and_signs_are_named():
    with pytest.raises(ConfigMatrixError, match='a_hat'):
        mass_from_a_hat(np.ones((3, 4)))
    with pytest.raises(ConfigMatrixError, match='first row'):
        mass_from_a_hat(-np.ones((4, 4)))
    with pytest.raises(ConfigMatrixError, match='rotor_positions'):
        cm_from_a_hat(np.ones((4, 4)), np.eye(3), np.zeros((5, 3)))
