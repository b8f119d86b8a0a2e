"""Every node a launch file names is installed under that name; every file it loads exists."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import (PackageNotFoundError, get_package_prefix,
                                         get_package_share_directory)

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / 'ufo_ws' / 'src').glob('*/launch/*.launch.xml'))
FIND_PKG_SHARE = re.compile(r'\$\(find-pkg-share ([A-Za-z0-9_]+)\)([^"\s]*)')


def missing_executables(launch_file: Path) -> list:
    """'pkg exec' of every <node> whose console script is not installed."""
    missing = []
    for node in ET.parse(launch_file).getroot().iter('node'):
        package, executable = node.get('pkg'), node.get('exec')
        try:
            exe = Path(get_package_prefix(package)) / 'lib' / package / executable
        except PackageNotFoundError:
            exe = None
        if exe is None or not exe.is_file():
            missing.append(f'{package} {executable}')
    return missing


def missing_files(launch_file: Path) -> list:
    """Every $(find-pkg-share pkg)/path the launch file loads that does not exist."""
    missing = []
    for package, relative in FIND_PKG_SHARE.findall(launch_file.read_text()):
        try:
            path = Path(get_package_share_directory(package)) / relative.lstrip('/')
        except PackageNotFoundError:
            path = None
        if path is None or not path.is_file():
            missing.append(f'{package}{relative}')
    return missing


def test_there_are_launch_files():
    assert LAUNCH_FILES, 'no launch files found'


@pytest.mark.parametrize('launch_file', LAUNCH_FILES, ids=lambda p: p.name)
def test_nodes_are_installed_and_loaded_files_exist(launch_file):
    assert list(ET.parse(launch_file).getroot().iter('node')), f'{launch_file.name}: no nodes'
    assert FIND_PKG_SHARE.search(launch_file.read_text()), f'{launch_file.name}: loads no file'
    assert missing_executables(launch_file) == []
    assert missing_files(launch_file) == []


def test_the_checks_catch_a_wrong_name_and_a_missing_file(tmp_path):
    broken = tmp_path / 'broken.launch.xml'
    broken.write_text(
        '<launch>\n'
        '  <node pkg="ufo_control" exec="controler">\n'
        '    <param from="$(find-pkg-share ufo_bringup)/config/no_such.yaml"/>\n'
        '  </node>\n'
        '  <node pkg="no_such_pkg" exec="x"/>\n'
        '</launch>\n')
    assert missing_executables(broken) == ['ufo_control controler', 'no_such_pkg x']
    assert missing_files(broken) == ['ufo_bringup/config/no_such.yaml']
