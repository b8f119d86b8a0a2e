"""Every node a launch file names is installed under that name; every file it loads exists."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / 'ufo_ws' / 'src').glob('*/launch/*.launch.xml'))
FIND_PKG_SHARE = re.compile(r'\$\(find-pkg-share ([A-Za-z0-9_]+)\)(\S*)')


def test_there_are_launch_files():
    assert LAUNCH_FILES, 'no launch files found'


@pytest.mark.parametrize('launch_file', LAUNCH_FILES, ids=lambda p: p.name)
def test_nodes_are_installed(launch_file):
    nodes = ET.parse(launch_file).getroot().iter('node')
    names = []
    for node in nodes:
        package, executable = node.get('pkg'), node.get('exec')
        exe = Path(get_package_prefix(package)) / 'lib' / package / executable
        assert exe.is_file(), f'{launch_file.name}: {package} {executable} is not installed'
        names.append(executable)
    assert names


@pytest.mark.parametrize('launch_file', LAUNCH_FILES, ids=lambda p: p.name)
def test_loaded_files_exist(launch_file):
    text = launch_file.read_text()
    references = FIND_PKG_SHARE.findall(text)
    assert references, f'{launch_file.name} loads no files'
    for package, relative in references:
        path = Path(get_package_share_directory(package)) / relative.lstrip('/')
        assert path.is_file(), f'{launch_file.name}: {path} does not exist'
