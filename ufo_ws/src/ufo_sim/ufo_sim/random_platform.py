"""random_platform: write an irregular, valid platform file (ufo_sim.core.random_platform).

    ./scripts/run ufo_sim random_platform --seed 7 --modules 6 --output p7.yaml
    ./scripts/run ufo_sim demo --platform p7.yaml

Without --output the file goes to standard output. An existing file is kept unless --force.
Bad arguments are one line on stderr and exit code 2; the file is written whole or not at all.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml
from ament_index_python.packages import get_package_share_directory
from ufo_common.core.modules import ModuleSpecError, load_modules

from ufo_sim.core.random_platform import MAX_MODULES, MIN_MODULES, RandomPlatformError, \
    random_platform


class _OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line ('random_platform: ...', exit 2), not usage + error."""

    def error(self, message):
        self.exit(2, f'random_platform: {message}\n')


def _seed(text: str) -> int:
    """A seed numpy's default_rng takes: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer >= 0, got {text!r}') from None
    if value < 0:
        raise argparse.ArgumentTypeError(f'expected an integer >= 0, got {value}')
    return value


def _parse_args(argv):
    parser = _OneLineParser(prog='random_platform', description=__doc__.split('\n')[0])
    parser.add_argument('--seed', type=_seed, required=True, help='seed of the draw, >= 0')
    parser.add_argument('--modules', type=int, required=True,
                        help=f'propelling modules, {MIN_MODULES}..{MAX_MODULES}')
    parser.add_argument('--modules-file', type=Path, default=None,
                        help="MODULES.yaml of the hardware (default: the paper's modules)")
    parser.add_argument('--output', type=Path, default=None, help='platform file to write')
    parser.add_argument('--force', action='store_true', help='replace an existing --output')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    modules_file = args.modules_file or (Path(get_package_share_directory('ufo_bringup'))
                                         / 'config' / 'modules_paper.yaml')
    try:
        modules = load_modules(modules_file)
        platform = random_platform(np.random.default_rng(args.seed), args.modules, modules,
                                   name=f'random-s{args.seed}-n{args.modules}')
    except (ModuleSpecError, RandomPlatformError) as err:
        print(f'random_platform: {err}', file=sys.stderr)
        return 2
    text = (f'# ./scripts/run ufo_sim random_platform --seed {args.seed} --modules '
            f'{args.modules}\n' + yaml.safe_dump(platform, sort_keys=False))
    if args.output is None:
        sys.stdout.write(text)
        return 0
    if args.output.exists() and not args.force:
        print(f'random_platform: {args.output} exists (use --force to replace it)',
              file=sys.stderr)
        return 2
    if args.output.is_dir():
        print(f'random_platform: --output {args.output}: is a directory', file=sys.stderr)
        return 2
    partial = args.output.with_name(args.output.name + '.partial')
    try:
        partial.write_text(text)
        partial.replace(args.output)
    except OSError as err:
        if partial.exists():        # False, not an error, when a parent is not a directory
            partial.unlink()
        print(f'random_platform: --output {args.output}: cannot write it: {err.strerror}',
              file=sys.stderr)
        return 2
    print(f'wrote {args.output}: {platform["description"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
