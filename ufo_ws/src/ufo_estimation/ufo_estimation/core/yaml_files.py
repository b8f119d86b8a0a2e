"""Reading the project's YAML files (MODULES.yaml, platform files, calibrations)."""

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
