"""parallel_axis and the configuration matrix (ufo_common.core.rigid_body) against closed forms."""

import numpy as np

from ufo_common.core.rigid_body import configuration_matrix, parallel_axis, thrust_torque_matrix


def test_a_point_mass_off_axis_adds_m_d_squared_about_the_other_axes():
    inertia = parallel_axis(np.zeros((3, 3)), 2.0, np.array([0.3, 0.0, 0.0]))
    np.testing.assert_allclose(inertia, np.diag([0.0, 0.18, 0.18]), atol=1e-15)


def test_products_of_inertia_follow_the_offset():
    own = np.diag([1e-3, 2e-3, 3e-3])
    inertia = parallel_axis(own, 0.5, np.array([0.1, 0.2, 0.0]))
    np.testing.assert_allclose(inertia, own + 0.5 * np.array([[0.04, -0.02, 0.0],
                                                              [-0.02, 0.01, 0.0],
                                                              [0.0, 0.0, 0.05]]), atol=1e-15)


def test_a_negative_mass_moves_the_inertia_back_to_the_cm():
    own = np.array([[2e-3, 1e-4, 0.0], [1e-4, 3e-3, -2e-4], [0.0, -2e-4, 4e-3]])
    offset = np.array([0.05, -0.12, 0.03])
    moved = parallel_axis(own, 0.7, offset)
    np.testing.assert_allclose(parallel_axis(moved, -0.7, offset), own, atol=1e-15)


def test_thrust_torque_columns_are_one_r_y_minus_r_x_and_the_drag_ratio():
    positions = np.array([[0.2, 0.0, 0.01], [0.0, 0.2, 0.0], [-0.2, 0.0, 0.0], [0.0, -0.2, 0.0]])
    drag = np.array([0.016, -0.016, 0.016, -0.016])
    np.testing.assert_array_equal(thrust_torque_matrix(positions, drag), [
        [1.0, 1.0, 1.0, 1.0], [0.0, 0.2, 0.0, -0.2], [-0.2, -0.0, 0.2, -0.0], drag])


def test_the_configuration_matrix_divides_force_by_mass_and_torque_by_inertia():
    positions = np.array([[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [-0.2, 0.0, 0.0], [0.0, -0.2, 0.0]])
    drag = np.array([0.016, -0.016, 0.016, -0.016])
    inertia = np.diag([0.01, 0.02, 0.04])
    matrix = configuration_matrix(positions, drag, 1.5, inertia)
    np.testing.assert_allclose(matrix, [
        np.full(4, 1.0 / 1.5), [0.0, 20.0, 0.0, -20.0], [-10.0, 0.0, 10.0, 0.0], drag / 0.04],
        atol=1e-12)
    # A full inertia couples the torques: A's torque rows solve I alpha = tau.
    full = inertia + np.array([[0.0, 1e-3, 0.0], [1e-3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    coupled = configuration_matrix(positions, drag, 1.5, full)
    np.testing.assert_allclose(full @ coupled[1:], thrust_torque_matrix(positions, drag)[1:],
                               atol=1e-12)
