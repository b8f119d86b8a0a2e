"""scaled_experiments: one flight config on vehicles from 0.03 kg to 3 kg (issue 9).

    . scripts/env.sh && python -m ufo_sim.scaled_experiments [--workers 2] [--profile hardware]
                                                            [--masses KG ...] [--json FILE]

Flies the 'scaled' jobs (ufo_sim.core.scaled_platform: a random platform of the paper's modules
Froude-scaled to each mass, seeded) with the shipped flight config (config/controller.yaml)
through ufo_sim.experiments.fly, and prints one Markdown table row per vehicle: mass, modules,
length scale, convergence from the take-off command (s), 20-50 s hover error and the maximum
error after lift-off (cm). docs/platforms.md ("Scaled and random platforms") has the table.
"""

import argparse
import json
import sys
from pathlib import Path

from ufo_sim.core.scaled_platform import HEXACOPTER_MASS_KG
from ufo_sim.experiments import Job, run_all

SCALED_MASSES_KG = (0.03, 0.06, 0.12, 0.25, 0.5, 1.0, 2.0, 3.0)
CONVERGENCE_TARGET_S = 15.0


def scaled_jobs(profile: str, masses_kg=SCALED_MASSES_KG, calibration_s: float = 30.0,
                flight_s: float = 60.0) -> list:
    """One 'scaled' Job per mass (kg), seeded 1, 2, ... in order."""
    return [Job('scaled', f'{mass:g} kg', seed, calibration_s, flight_s, profile=profile,
                mass_kg=float(mass))
            for seed, mass in enumerate(masses_kg, start=1)]


def scaled_table(results: list) -> str:
    """A Markdown table of the scaled flights' results (ufo_sim.experiments.fly's dicts)."""
    lines = ['| mass, kg | modules | seed | convergence, s | hover 20-50 s x/y/z, cm '
             '| max error, cm | |', '|---|---|---|---|---|---|---|']
    for result in results:
        job = result['job']
        modules = 4 if job['mass_kg'] < HEXACOPTER_MASS_KG else 6
        if 'mass_kg' not in result:          # refused before the flight: the reason
            lines.append(f"| {job['mass_kg']:g} | {modules} | {job['seed']} | | | | "
                         f"{result['crash_reason']} |")
            continue
        converged = result.get('convergence_s')
        hover = (result.get('hover_error_cm') or {}).get('t20_50')
        hover_text = '{x:.2f} / {y:.2f} / {z:.2f}'.format(**hover) if hover else '-'
        worst = result.get('max_error_cm')
        worst_text = f'{worst:.1f}' if isinstance(worst, (int, float)) else '-'
        verdict = ('crashed' if result.get('crashed') else
                   'ok' if converged is not None and converged <= CONVERGENCE_TARGET_S
                   else 'slow')
        lines.append(f"| {result['mass_kg']['true']:.3f} | {modules} | {job['seed']} | "
                     f"{'-' if converged is None else f'{converged:.1f}'} | {hover_text} | "
                     f"{worst_text} | {verdict} |")
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='scaled_experiments',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--workers', type=int, default=2, help='parallel flights')
    parser.add_argument('--profile', default='hardware', help='sim profile (ideal, hardware)')
    parser.add_argument('--masses', type=float, nargs='+', default=list(SCALED_MASSES_KG),
                        help='vehicle masses, kg')
    parser.add_argument('--json', type=Path, default=None,
                        help="also write the flights' results (fly's dicts) to this file")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.workers < 1:
        print(f'scaled_experiments: --workers must be >= 1, got {args.workers}',
              file=sys.stderr)
        return 2
    results = run_all(scaled_jobs(args.profile, args.masses), args.workers, tag='scaled')
    print(scaled_table(results))
    if args.json is not None:
        args.json.write_text(json.dumps(results, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
