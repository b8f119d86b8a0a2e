"""Reading the project's YAML files: MODULES.yaml, platforms, calibrations, ROS 2 parameters."""

from pathlib import Path
from typing import Type, Union

import yaml


def load_yaml(path: Union[str, Path], error: Type[Exception] = ValueError):
    """The parsed document of the YAML file at ``path``; ``error`` naming the path and the reason
    when the file cannot be read or is not valid YAML."""
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as err:
        raise error(f'{path}: cannot read: {err.strerror}') from None
    except yaml.YAMLError as err:
        raise error(f'{path}: not valid YAML: {err}') from None


def load_node_parameters(path: Union[str, Path], node: str,
                         error: Type[Exception] = ValueError) -> dict:
    """The ``/**/node: ros__parameters:`` (or ``node:``) mapping of a ROS 2 parameters file
    (config/*.yaml), keys as written ('gains.k_d', 'mission.hover_position', ...); ``error``
    naming the path and the node when the file has none. ``/**/node`` applies to the node in
    any namespace (``/ufo`` by default, or a remapped one); ``node`` only outside a namespace."""
    document = load_yaml(path, error)
    key = f'/**/{node}' if isinstance(document, dict) and f'/**/{node}' in document else node
    try:
        parameters = document[key]['ros__parameters']
    except (KeyError, TypeError):
        raise error(f'{path}: no /**/{node}: ros__parameters: section') from None
    if not isinstance(parameters, dict):
        raise error(f'{path}: {key}.ros__parameters is not a mapping')
    return dict(parameters)
