"""Puts every package source dir on sys.path so tests import the sources they sit beside, and
gives each pytest-xdist worker a DDS domain of its own (the tests' graphs must not meet)."""
import os
import sys
from pathlib import Path

# ./scripts/test.sh picks a private ROS_DOMAIN_ID; worker gwK moves it by 100 K within 1-232 (the
# domains Fast DDS maps to ports; distinct for up to 58 workers, never 0, a user's default),
# before any test creates a context or starts a node.
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
if _worker.startswith('gw') and _worker[2:].isdigit():
    _domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    os.environ['ROS_DOMAIN_ID'] = str(1 + (_domain - 1 + 100 * int(_worker[2:])) % 232)

# tests/ itself too: graph_checks, the graph-level tests' shared helpers
sys.path.insert(0, str(Path(__file__).parent / 'tests'))
for package_dir in sorted((Path(__file__).parent / 'ufo_ws' / 'src').iterdir()):
    if (package_dir / 'setup.py').exists() and str(package_dir) not in sys.path:
        sys.path.insert(0, str(package_dir))
