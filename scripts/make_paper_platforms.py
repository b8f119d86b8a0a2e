#!/usr/bin/env python3
"""Derive the simulator's platform files A-F (ufo_ws/src/ufo_sim/platforms/*.yaml) from the paper.

The paper gives, per platform, the total mass, the CAD inertia I_cad and the CAD configuration
matrix A_cad (tables.yaml). I_cad @ A_cad[1:4] = [r_y; -r_x; c_i] per rotor (eqn.dynamicmodel2),
so the rotor positions relative to the CM and the spins (sign of c_i) are fixed by the tables.
What the tables do not give is chosen here, deterministically:

- the platform frame has its origin at the true CM and the control module's axes (yaw 0), so the
  body axes are the platform axes and A_cad applies directly;
- payload: uniform solid cylinder (A-E; diameter = twice the mean distance of the propelling
  modules' mount points from the payload centre, clipped to the paper's 13-16 cm) or the
  0.50 x 0.20 x 0.11 m wood block (F); payload mass = paper total - module masses (total exact);
- module yaw = atan2 of the rotor from the payload centre (module x axis outward along the arm);
- fitted by least squares to the CAD inertia (all six components, which is the same as fitting
  rows 2-4 of A because the rotor arms are fixed): the payload centre (which must put the CM at
  the origin), the disc thickness (2-5 cm), the height of the propelling modules' mount (one
  level for A-D, which the paper has at one height; per module for E and F, which it has at
  different heights), and the control module's offset from the payload centre (within 2 cm for
  A-E, "near the centre"; anywhere on the top face of F's block, where the paper does not say).
  The control module stands on the payload's top face (its IMU 3 cm above it).

Usage: python scripts/make_paper_platforms.py [--tables PATH] [--out DIR] [--report] [A ... F]
Rerunnable; the same tables give byte-identical files. --report prints the docs/platforms.md table.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'ufo_ws/src/ufo_sim'), str(ROOT / 'ufo_ws/src/ufo_estimation')]
from ufo_common.core.modules import load_modules  # noqa: E402
from ufo_sim.core.platform import build_model, load_platform  # noqa: E402

MODULES_FILE = ROOT / 'ufo_ws/src/ufo_bringup/config/modules_paper.yaml'
CONTROL_IMU_ABOVE_TOP = 0.03      # m, the control module's IMU above the payload's top face
DISC_DIAMETER_RANGE = (0.13, 0.16)  # m, the paper's printed discs
BLOCK_SIZE = (0.50, 0.20, 0.11)   # m, platform F's wood block
CM_WEIGHT = 1.0e3                 # residual weight per metre of CM offset from the origin

# Bounds of the fitted choices per platform: disc thickness (m) or None for F's block; mount
# heights 'one' (all modules level), 'alternate' (odd modules above, even below the mid-plane)
# or 'free' (each its own); how far mounts may leave the payload's faces (m, brackets); the
# control module's offset bound from the payload centre (m) and the x offsets to start from.
CHOICES = {
    'A': dict(thickness=(0.02, 0.05), heights='one', bracket=0.0, control_offset=(0.02, 0.02)),
    'B': dict(thickness=(0.02, 0.05), heights='one', bracket=0.0, control_offset=(0.02, 0.02)),
    'C': dict(thickness=(0.02, 0.05), heights='one', bracket=0.0, control_offset=(0.02, 0.02)),
    'D': dict(thickness=(0.02, 0.05), heights='one', bracket=0.0, control_offset=(0.02, 0.02)),
    'E': dict(thickness=(0.02, 0.05), heights='alternate', bracket=0.06,
              control_offset=(0.02, 0.02)),
    'F': dict(thickness=None, heights='free', bracket=0.0, control_offset=(0.20, 0.07),
              control_starts=(-0.12, 0.0, 0.12)),
}


def rotor_layout(tables: dict, name: str):
    """Rotor xy relative to the CM (N,2), m, and spins from I_cad @ A_cad[1:4] = [r_y; -r_x; c]."""
    arms = np.array(tables['inertia_cad'][name]) @ np.array(tables['config_matrix_cad'][name])[1:4]
    rotors = np.column_stack([-arms[1], arms[0]])
    spins = ['cw' if c > 0 else 'ccw' for c in arms[2]]
    return rotors, spins


class PlatformFit:
    """Maps the fitted parameter vector of one platform to a platform mapping and residuals."""

    def __init__(self, tables: dict, name: str, modules):
        self.name = name
        self.modules = modules
        self.choices = CHOICES[name]
        self.rotors, self.spins = rotor_layout(tables, name)
        self.num_rotors = len(self.spins)
        paper = tables['platforms'][name]
        self.payload_mass = paper['total_mass'] - modules.control.mass \
            - self.num_rotors * modules.propelling.mass
        self.description = (f"Paper platform {name}: {self.num_rotors} propelling modules, "
                            f"{paper['payload']}; derived by scripts/make_paper_platforms.py")
        self.inertia_cad = np.array(tables['inertia_cad'][name])
        self.config_cad = np.array(tables['config_matrix_cad'][name])
        self.mount_to_imu = -modules.propelling.mount_offset  # module frame, m
        self.num_heights = 1 if self.choices['heights'] == 'one' else self.num_rotors

    def starts_and_bounds(self):
        """Start vectors and (lower, upper) bounds: [centre x, y, thickness, dx, dy, heights...];
        heights are fractions of (thickness / 2 + bracket) above the payload's mid-plane."""
        thickness = self.choices['thickness'] or (BLOCK_SIZE[2], BLOCK_SIZE[2] + 1e-9)
        lower_heights = np.full(self.num_heights, -1.0)
        upper_heights = np.full(self.num_heights, 1.0)
        if self.choices['heights'] == 'alternate':
            upper_heights[1::2] = 0.0
            lower_heights[0::2] = 0.0
        dx, dy = self.choices['control_offset']
        lower = np.r_[-0.1, -0.1, thickness[0], -dx, -dy, lower_heights]
        upper = np.r_[0.1, 0.1, thickness[1], dx, dy, upper_heights]
        starts = []
        for control_x in self.choices.get('control_starts', (0.0,)):
            start = np.r_[0.0, 0.0, np.mean(thickness), control_x, 0.0,
                          (lower_heights + upper_heights) / 2.0]
            starts.append(start)
        return starts, (lower, upper)

    def mapping(self, params: np.ndarray) -> dict:
        """The platform file mapping for ``params`` (payload centre z = 0 before re-centring)."""
        centre = params[0:2]
        thickness = float(params[2]) if self.choices['thickness'] else BLOCK_SIZE[2]
        reach = thickness / 2.0 + self.choices['bracket']
        heights = reach * np.broadcast_to(params[5:], (self.num_rotors,))
        yaws = np.arctan2(self.rotors[:, 1] - centre[1], self.rotors[:, 0] - centre[0])
        if self.choices['thickness'] is None:
            shape, size = 'box', list(BLOCK_SIZE)
        else:
            mount_radius = np.hypot(*(self.rotors - centre).T) - self.mount_to_imu[0]
            shape = 'cylinder'
            size = [float(np.clip(2.0 * mount_radius.mean(), *DISC_DIAMETER_RANGE)), thickness]
        top = size[-1] / 2.0
        return {
            'name': self.name,
            'description': self.description,
            'payload': {'mass': float(self.payload_mass), 'shape': shape, 'size': size,
                        'center': [float(centre[0]), float(centre[1]), 0.0]},
            'control_module': {'position': [float(centre[0] + params[3]),
                                            float(centre[1] + params[4]),
                                            top + CONTROL_IMU_ABOVE_TOP], 'yaw': 0.0},
            'propelling_modules': [
                {'position': [float(x), float(y), float(z + self.mount_to_imu[2])],
                 'yaw': float(yaw), 'spin': spin}
                for (x, y), z, yaw, spin in zip(self.rotors, heights, yaws, self.spins)],
        }

    def residuals(self, params: np.ndarray) -> np.ndarray:
        model = build_model(load_platform(self.mapping(params)), self.modules)
        scale = np.trace(self.inertia_cad) / 3.0
        upper = np.triu_indices(3)
        return np.concatenate([CM_WEIGHT * model.cm_platform[:2],
                               (model.inertia - self.inertia_cad)[upper] / scale])

    def fitted_mapping(self) -> dict:
        """Least-squares fit, then the origin moved to the CM and numbers rounded to 0.1 mm."""
        starts, bounds = self.starts_and_bounds()
        fits = [least_squares(self.residuals, start, bounds=bounds, x_scale='jac', xtol=1e-10,
                              ftol=1e-10, gtol=1e-10, max_nfev=1500) for start in starts]
        data = self.mapping(min(fits, key=lambda fit: fit.cost).x)
        cm = build_model(load_platform(data), self.modules).cm_platform
        shift = lambda point: [round(float(v - c), 4) for v, c in zip(point, cm)]  # noqa: E731
        data['payload']['center'] = shift(data['payload']['center'])
        data['payload']['mass'] = round(data['payload']['mass'], 4)
        data['payload']['size'] = [round(v, 4) for v in data['payload']['size']]
        data['control_module']['position'] = shift(data['control_module']['position'])
        for module in data['propelling_modules']:
            module['position'] = shift(module['position'])
            module['yaw'] = round(module['yaw'], 4)
        return data


def report_row(name: str, data: dict, tables: dict, modules) -> str:
    model = build_model(load_platform(data), modules)
    inertia_cad = np.array(tables['inertia_cad'][name])
    config_cad = np.array(tables['config_matrix_cad'][name])
    diag_error = np.diag(model.inertia) / np.diag(inertia_cad) - 1.0
    row_error = np.abs(model.config_matrix - config_cad).max(axis=1)
    fmt = lambda values, spec: ', '.join(format(v, spec) for v in values)  # noqa: E731
    return (f"| {name} | {model.num_rotors} | {model.mass:.4f} / "
            f"{tables['platforms'][name]['total_mass']:.4f} | "
            f"{fmt(np.diag(model.inertia) * 1e3, '.2f')} / "
            f"{fmt(np.diag(inertia_cad) * 1e3, '.2f')} | "
            f"{fmt(diag_error * 100, '+.1f')} | {fmt(row_error, '.2f')} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--tables', type=Path,
                        default=ROOT.parent / 'shared' / 'paper' / 'tables.yaml')
    parser.add_argument('--out', type=Path, default=ROOT / 'ufo_ws/src/ufo_sim/platforms')
    parser.add_argument('--report', action='store_true', help='print the docs table')
    parser.add_argument('names', nargs='*', metavar='NAME',
                        help=f'platforms to write, of {list(CHOICES)} (default: all)')
    args = parser.parse_args()
    tables = yaml.safe_load(args.tables.read_text())
    modules = load_modules(MODULES_FILE)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    unknown = sorted(set(args.names) - set(CHOICES))
    if unknown:
        parser.error(f'unknown platform(s) {unknown}; choose from {list(CHOICES)}')
    for name in args.names or list(CHOICES):
        data = PlatformFit(tables, name, modules).fitted_mapping()
        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        (args.out / f'{name}.yaml').write_text(
            "# Generated by scripts/make_paper_platforms.py from the paper's tables; do not edit.\n"
            + text)
        rows.append(report_row(name, data, tables, modules))
    if args.report:
        print('| platform | N | mass truth / paper (kg) | inertia diag truth / CAD (1e-3 kg m^2) '
              '| diag error (%) | max abs(A - A_cad) per row |')
        print('| --- | --- | --- | --- | --- | --- |')
        print('\n'.join(rows))


if __name__ == '__main__':
    main()
