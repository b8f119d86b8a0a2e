"""Puts every package source dir on sys.path so tests import the sources they sit beside."""
import sys
from pathlib import Path

for package_dir in sorted((Path(__file__).parent / 'ufo_ws' / 'src').iterdir()):
    if (package_dir / 'setup.py').exists() and str(package_dir) not in sys.path:
        sys.path.insert(0, str(package_dir))
