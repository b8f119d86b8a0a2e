"""Platform files and the rigid-body truth: the paper's six platforms against its tables, the
mass-property formulas against brute-force integration, and the refusals of bad layouts."""

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from ufo_common.core.constants import GRAVITY
from ufo_common.core.modules import load_modules
from ufo_sim.core.platform import (MIN_ROTOR_SPACING_M, PayloadGeometry, PlatformError,
                                   build_model, hover_thrust, load_platform, paper_platform_path,
                                   payload_inertia)

MODULES = load_modules(Path(__file__).resolve().parents[2]
                       / 'ufo_bringup/config/modules_paper.yaml')

# The paper's tables (tables.yaml): total mass (kg), CAD inertia diagonal (kg m^2), CAD A.
PAPER = {
    'A': (0.9775, [7.29e-3, 7.26e-3, 1.36e-2],
          [[1.02] * 4, [0.25, -26.21, -0.11, 26.29], [-26.37, 0.88, 26.39, 0.27],
           [1.16, -1.23, 1.21, -1.13]]),
    'B': (1.2653, [1.06e-2, 1.04e-2, 1.99e-2],
          [[0.79] * 6, [0.22, 15.79, 15.63, -0.03, -15.60, -15.28],
           [18.40, 9.00, -9.36, -18.41, -8.99, 9.26], [0.83, -0.76, 0.84, -0.83, 0.76, -0.84]]),
    'C': (1.6513, [2.09e-2, 2.12e-2, 4.09e-2],
          [[0.61] * 8, [11.10, 7.98, 0.19, -7.69, -10.90, -7.88, -0.08, 7.67],
           [-0.12, -7.65, -10.83, -7.60, 0.11, 7.81, 10.99, 7.64],
           [0.40, -0.40, 0.40, -0.40, 0.40, -0.40, 0.40, -0.40]]),
    'D': (0.9980, [7.85e-3, 6.39e-3, 1.33e-2],
          [[1.00] * 4, [-21.82, 21.56, 17.34, -6.59], [12.76, 20.97, -9.84, -29.41],
           [1.17, -0.91, 1.25, -1.49]]),
    'E': (1.3468, [9.98e-3, 9.59e-3, 1.37e-2],
          [[0.74] * 6, [0.21, 13.52, 14.68, 0.09, -13.77, -14.87],
           [16.67, 7.98, -7.97, -17.03, -8.15, 8.23], [1.31, -1.09, 1.14, -1.31, 1.09, -1.14]]),
    'F': (2.0812, [1.98e-2, 5.89e-2, 7.38e-2],
          [[0.48] * 8, [9.05, 8.96, 3.23, -7.05, -8.09, -8.15, -7.02, 3.42],
           [1.54, -1.31, -5.01, -4.68, -1.27, 1.60, 4.55, 4.97],
           [0.43, 0.08, 0.38, -0.31, -0.01, -0.46, -0.07, -0.19]]),
}
# Reported in docs/platforms.md: relative error of the inertia diagonal, and of A's torque rows
# (max |A - A_cad| over the row's largest |A_cad|).
INERTIA_TOLERANCE = {'A': 0.03, 'B': 0.03, 'C': 0.015, 'D': 0.04, 'E': 0.01, 'F': 0.055}
ARM_ROW_TOLERANCE = {'A': 0.03, 'B': 0.03, 'C': 0.02, 'D': 0.04, 'E': 0.01, 'F': 0.055}


def plus_layout(arm=0.19, payload_mass=0.2, payload_center=(0.0, 0.0, 0.0)):
    """A platform mapping: a plus of four modules around a disc, spins alternating."""
    angles = np.radians([0.0, -90.0, 180.0, 90.0])
    return {
        'name': 'plus',
        'payload': {'mass': payload_mass, 'shape': 'cylinder', 'size': [0.15, 0.02],
                    'center': list(payload_center)},
        'control_module': {'position': [0.0, 0.0, 0.04], 'yaw': 0.0},
        'propelling_modules': [
            {'position': [float(arm * np.cos(a)), float(arm * np.sin(a)), 0.02], 'yaw': float(a),
             'spin': 'cw' if k % 2 == 0 else 'ccw'} for k, a in enumerate(angles)],
    }


@pytest.mark.parametrize('name', sorted(PAPER))
def test_paper_platforms_match_the_tables(name):
    total_mass, inertia_diag, config_cad = PAPER[name]
    config_cad = np.array(config_cad)
    model = build_model(load_platform(paper_platform_path(name)), MODULES)
    assert model.name == name and model.num_rotors == config_cad.shape[1]
    assert model.mass == pytest.approx(total_mass, abs=1e-3)
    np.testing.assert_allclose(np.diag(model.inertia), inertia_diag,
                               rtol=INERTIA_TOLERANCE[name])
    assert np.abs(model.config_matrix[0] - config_cad[0]).max() < 0.01
    for row in (1, 2):
        error = np.abs(model.config_matrix[row] - config_cad[row]).max()
        assert error <= ARM_ROW_TOLERANCE[name] * np.abs(config_cad[row]).max(), (row, error)
    assert np.abs(model.config_matrix[3] - config_cad[3]).max() < 0.25
    # Spins alternate around every prototype; where the inertia products are small (A-E) they
    # are the signs of the paper's yaw row. |c| comes from MODULES.yaml.
    spins = np.sign(model.drag_torque_ratios)
    np.testing.assert_array_equal(spins, (-1.0) ** np.arange(model.num_rotors))
    if name != 'F':
        np.testing.assert_array_equal(spins, np.sign(config_cad[3]))
    np.testing.assert_allclose(np.abs(model.drag_torque_ratios), 0.016)


def test_platform_a_is_a_plus_with_19_cm_arms_about_its_cm():
    model = build_model(load_platform(paper_platform_path('A')), MODULES)
    arms = np.linalg.norm(model.rotor_positions_cm[:, :2], axis=1)
    np.testing.assert_allclose(arms, 0.19, atol=0.003)
    headings = np.arctan2(model.rotor_positions_cm[:, 1], model.rotor_positions_cm[:, 0])
    expected = np.radians([0.0, -90.0, 180.0, 90.0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (headings - expected))), 0.0, atol=0.045)
    np.testing.assert_allclose(model.cm_platform, 0.0, atol=1e-4)   # origin at the CM


@pytest.mark.parametrize('name', sorted(PAPER))
def test_model_geometry_is_consistent(name):
    platform = load_platform(paper_platform_path(name))
    model = build_model(platform, MODULES)
    n = model.num_rotors
    np.testing.assert_allclose(model.imu_positions_body.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(model.rotor_positions_cm,
                               model.imu_positions_body[1:] + model.gc_from_cm, atol=1e-12)
    for rotation in model.imu_rotations:
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(model.imu_rotations[0], np.eye(3))
    # Module x axes point outward, away from the payload centre.
    outward = model.rotor_positions_cm - model.payload_center_cm
    assert np.all(np.einsum('ki,ki->k', model.imu_rotations[1:, :, 0], outward) > 0.0)
    # eqn.dynamicmodel2 rebuilt from the arms: diag(m, I) A = A_u.
    wrench = np.vstack([np.ones(n), model.rotor_positions_cm[:, 1],
                        -model.rotor_positions_cm[:, 0], model.drag_torque_ratios])
    np.testing.assert_allclose(model.mass * model.config_matrix[0], wrench[0])
    np.testing.assert_allclose(model.inertia @ model.config_matrix[1:], wrench[1:], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(model.inertia) > 0.0)
    # The module CMs, masses and payload reproduce the CM at the origin of the body offsets.
    masses = [MODULES.control.mass] + [MODULES.propelling.mass] * n
    moment = np.array(masses) @ model.module_cm_positions \
        + platform.payload.mass * model.payload_center_cm
    np.testing.assert_allclose(moment, 0.0, atol=1e-12)
    np.testing.assert_array_equal(model.max_thrust, np.full(n, 6.5))


@pytest.mark.parametrize('name', sorted(PAPER))
def test_hover_thrust_hovers_within_limits(name):
    model = build_model(load_platform(paper_platform_path(name)), MODULES)
    thrust = hover_thrust(model)
    np.testing.assert_allclose(model.config_matrix @ thrust, [GRAVITY, 0.0, 0.0, 0.0], atol=1e-9)
    assert np.all(thrust >= 0.0) and np.all(thrust <= model.max_thrust)
    assert thrust.sum() == pytest.approx(model.mass * GRAVITY)


@pytest.mark.parametrize('payload', [
    PayloadGeometry(0.3, 'cylinder', np.array([0.14, 0.03]), np.zeros(3)),
    PayloadGeometry(0.8, 'box', np.array([0.5, 0.2, 0.11]), np.zeros(3)),
])
def test_payload_inertia_matches_integration_over_the_solid(payload):
    # Midpoint grid over the bounding box, keeping the points inside the solid.
    half = (np.r_[payload.size[0], payload.size[0], payload.size[1]] / 2.0
            if payload.shape == 'cylinder' else payload.size / 2.0)
    axes = [np.linspace(-h, h, 121)[:-1] + h / 120.0 for h in half]
    x, y, z = (a.ravel() for a in np.meshgrid(*axes, indexing='ij'))
    if payload.shape == 'cylinder':
        inside = x ** 2 + y ** 2 <= half[0] ** 2
        x, y, z = x[inside], y[inside], z[inside]
    points = np.column_stack([x, y, z])
    mass_per_point = payload.mass / len(points)
    integrated = mass_per_point * ((points ** 2).sum(axis=1).sum() * np.eye(3) - points.T @ points)
    np.testing.assert_allclose(payload_inertia(payload), integrated, rtol=5e-3, atol=1e-9)


def test_parallel_axis_adds_module_offsets():
    # Moving the whole layout does not change the inertia about the CM, A or the IMU geometry.
    base = build_model(load_platform(plus_layout()), MODULES)
    shifted = copy.deepcopy(plus_layout())
    for part in [shifted['payload']['center'], shifted['control_module']['position']] + \
            [m['position'] for m in shifted['propelling_modules']]:
        part[0] += 0.3
        part[2] -= 0.1
    moved = build_model(load_platform(shifted), MODULES)
    np.testing.assert_allclose(moved.inertia, base.inertia, atol=1e-12)
    np.testing.assert_allclose(moved.config_matrix, base.config_matrix, atol=1e-9)
    np.testing.assert_allclose(moved.imu_positions_body, base.imu_positions_body, atol=1e-12)
    np.testing.assert_allclose(moved.cm_platform, base.cm_platform + [0.3, 0.0, -0.1], atol=1e-12)


def test_control_module_yaw_turns_the_body_axes():
    data = plus_layout()
    data['control_module']['yaw'] = np.pi / 2
    turned = build_model(load_platform(data), MODULES)
    base = build_model(load_platform(plus_layout()), MODULES)
    to_body = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # Rz(-90 deg)
    np.testing.assert_allclose(turned.rotor_positions_cm, base.rotor_positions_cm @ to_body.T,
                               atol=1e-12)
    np.testing.assert_allclose(turned.imu_rotations[1], to_body @ base.imu_rotations[1],
                               atol=1e-12)


def test_a_platform_file_on_disk_loads_like_its_mapping(tmp_path):
    path = tmp_path / 'plus.yaml'
    path.write_text(yaml.safe_dump(plus_layout()))
    from_file = build_model(load_platform(path), MODULES)
    from_mapping = build_model(load_platform(plus_layout()), MODULES)
    np.testing.assert_array_equal(from_file.config_matrix, from_mapping.config_matrix)
    with pytest.raises(PlatformError, match='cannot read'):
        load_platform(tmp_path / 'missing.yaml')
    (tmp_path / 'bad.yaml').write_text('name: [unclosed')
    with pytest.raises(PlatformError, match='not valid YAML'):
        load_platform(tmp_path / 'bad.yaml')


def _broken(change):
    data = copy.deepcopy(plus_layout())
    change(data)
    return data


@pytest.mark.parametrize('change, message', [
    (lambda d: d['payload'].pop('mass'), r'payload\.mass: missing'),
    (lambda d: d.pop('control_module'), r'platform\.control_module: missing'),
    (lambda d: d['propelling_modules'][2].update(spin='left'), r'propelling_modules\[2\]\.spin'),
    (lambda d: d['propelling_modules'][1].pop('yaw'), r'propelling_modules\[1\]\.yaw: missing'),
    (lambda d: d['propelling_modules'].pop(), r'at least 4 propelling modules.*got 3'),
    (lambda d: d['propelling_modules'][0].update(position=[0.1, float('nan'), 0.0]),
     r'propelling_modules\[0\]\.position: must be finite'),
    (lambda d: d['payload'].update(shape='sphere'), r"payload\.shape: unknown shape 'sphere'"),
    (lambda d: d['payload'].update(size=[0.1, 0.1, 0.1]), r'payload\.size: expected shape \(2,\)'),
    (lambda d: d['payload'].update(mass=-1.0), r'payload\.mass: must be positive'),
    (lambda d: d['control_module'].update(tilt=0.1),
     r"control_module: unknown key\(s\) \['tilt'\]"),
])
def test_bad_files_name_the_problem(change, message):
    with pytest.raises(PlatformError, match=message):
        load_platform(_broken(change))


@pytest.mark.parametrize('offset', [[0.0, 0.0, 0.0], [0.05, 0.05, 0.0], [0.0, 0.0, 0.10]],
                         ids=['same place', '7 cm apart', 'stacked 10 cm above'])
def test_rotors_closer_than_a_propeller_radius_are_refused_naming_both(offset):
    def move_module_2_next_to_module_1(data):     # module 1 ccw, module 2 cw: opposite spins
        modules = data['propelling_modules']
        modules[2]['position'] = list(np.add(modules[1]['position'], offset))
    apart = np.hypot(offset[0], offset[1])
    with pytest.raises(PlatformError, match=rf'propelling_modules\[1\] and propelling_modules'
                                            rf'\[2\]: rotor axes {apart:.3f} m apart in plan'):
        load_platform(_broken(move_module_2_next_to_module_1))


def test_rotors_a_propeller_radius_apart_are_accepted():
    def module_2_one_radius_from_module_1(data):
        modules = data['propelling_modules']
        modules[2]['position'] = list(np.add(modules[1]['position'],
                                             [MIN_ROTOR_SPACING_M + 1e-4, 0.0, 0.0]))
    assert load_platform(_broken(module_2_one_radius_from_module_1)).num_rotors == 4


def test_collinear_layout_cannot_roll():
    def all_on_x_axis(data):
        for module, x in zip(data['propelling_modules'], [0.19, 0.10, -0.19, -0.10]):
            module['position'] = [x, 0.0, 0.02]
            module['yaw'] = 0.0 if x > 0 else np.pi
    with pytest.raises(PlatformError, match=r'weakest: roll torque \(body x\).*singular values'):
        build_model(load_platform(_broken(all_on_x_axis)), MODULES)


def test_same_spin_everywhere_cannot_yaw():
    def all_cw(data):
        for module in data['propelling_modules']:
            module['spin'] = 'cw'
    with pytest.raises(PlatformError, match=r'weakest: (yaw torque|thrust)'):
        build_model(load_platform(_broken(all_cw)), MODULES)


def test_too_heavy_payload_is_refused():
    with pytest.raises(PlatformError, match=r'too heavy to hover: total max thrust 26.00 N'):
        build_model(load_platform(plus_layout(payload_mass=2.0)), MODULES)


def test_cm_outside_the_rotors_cannot_hover_level():
    lopsided = plus_layout(payload_mass=0.4, payload_center=(0.6, 0.0, 0.0))
    with pytest.raises(PlatformError, match='cannot hover with zero torque'):
        build_model(load_platform(lopsided), MODULES)


def test_paper_platform_path_resolves_and_refuses_bad_names():
    assert paper_platform_path('F').name == 'F.yaml' and paper_platform_path('F').is_file()
    with pytest.raises(PlatformError, match='no Z.yaml'):
        paper_platform_path('Z')
    with pytest.raises(PlatformError, match='bare platform name'):
        paper_platform_path('../A')
