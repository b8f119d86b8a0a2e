"""Config dataclasses as node parameters, ROS-free: one default per parameter.

A config dataclass is the single home of its parameters. Each field that is a node parameter is
declared with :func:`parameter` (its default, description, unit, range, and whether it may change
at runtime) or :func:`nested` (a config dataclass of its own under a name prefix, optionally
switched on and off by a parameter of its own); fields without either are not parameters.
:func:`parameter_table` lists a config's parameters with their names and defaults (what a node
declares, ufo_common.node_support.declare_config), :func:`config_from_parameters` builds the
config back from values by name (a node's parameters, or a ROS 2 parameters file read by
ufo_common.core.yaml_files.load_node_parameters): a name it does not give keeps the default.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Tuple, Type

METADATA_KEY = 'ufo_parameter'


class ParameterValueError(ValueError):
    """A parameter's value is not one the config takes; the message names the parameter."""


@dataclass(frozen=True)
class ParameterSpec:
    """What a node shows about a parameter. description: one line; unit: e.g. 's', 'Hz', 'm'
    ('' for none); low, high: the allowed range (both or neither; numbers only); choices: the
    allowed values of a string (or switch) parameter; read_only: fixed once the node runs (a
    runtime change is refused by name); name: the parameter's name relative to its prefix when
    it is not the field's (the YAML keys users already have, e.g. 'control_rate' for
    control_rate_hz)."""
    description: str
    unit: str = ''
    low: Optional[float] = None
    high: Optional[float] = None
    choices: Tuple = ()
    read_only: bool = False
    name: Optional[str] = None

    @property
    def text(self) -> str:
        """The description as a node shows it: with the unit and the choices."""
        text = f'{self.description}, {self.unit}' if self.unit else self.description
        return f'{text} (one of {", ".join(map(str, self.choices))})' if self.choices else text


@dataclass(frozen=True)
class Switch:
    """A parameter that switches a nested config on or off. name: the parameter's full name;
    on, off: its two values; off_value: makes the field's value when off (e.g. None, or a
    config's off()); the switch's default is off when the field's default equals off_value()."""
    name: str
    description: str
    on: Any
    off: Any
    off_value: Callable[[], Any]
    read_only: bool = False


@dataclass(frozen=True)
class Nested:
    """A config dataclass ``config_class`` whose parameters are named ``prefix`` + theirs."""
    config_class: type
    prefix: str
    switch: Optional[Switch] = None


@dataclass(frozen=True)
class Parameter:
    """One row of :func:`parameter_table`: the full name, the default and the spec; path: the
    field names from the top config down to the field."""
    name: str
    default: Any
    spec: ParameterSpec
    path: Tuple[str, ...]


def parameter(default=dataclasses.MISSING, *, description: str, unit: str = '',
              low: Optional[float] = None, high: Optional[float] = None, choices: Tuple = (),
              read_only: bool = False, name: Optional[str] = None,
              default_factory=dataclasses.MISSING) -> dataclasses.Field:
    """A dataclass field that is a node parameter (ParameterSpec gives the meaning of each
    argument). Tuples are the defaults of array parameters (a list default would be shared)."""
    if (low is None) != (high is None):
        raise ParameterValueError(f'{description}: give both low and high or neither')
    spec = ParameterSpec(description=description, unit=unit, low=low, high=high,
                         choices=tuple(choices), read_only=read_only, name=name)
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={METADATA_KEY: spec})


def nested(config_class: type, *, prefix: str, switch: Optional[Switch] = None,
           default=dataclasses.MISSING) -> dataclasses.Field:
    """A field holding a config dataclass whose parameters are named ``prefix`` + theirs
    (prefix '' puts them beside the parent's). Its default is ``default`` if given (e.g. None
    for a switched-off config), else config_class()."""
    factory = config_class if default is dataclasses.MISSING else dataclasses.MISSING
    return dataclasses.field(default=default, default_factory=factory,
                             metadata={METADATA_KEY: Nested(config_class, prefix, switch)})


def _base(value, meta: Nested):
    """The instance a nested config's parameters start from: the field's default, or the
    config class's defaults when the field is switched off by default."""
    return value if isinstance(value, meta.config_class) else meta.config_class()


def _switch_spec(switch: Switch) -> ParameterSpec:
    return ParameterSpec(description=switch.description, choices=(switch.on, switch.off),
                         read_only=switch.read_only)


def parameter_table(config, prefix: str = '', path: Tuple[str, ...] = ()) -> Tuple[Parameter, ...]:
    """The parameters of ``config`` (a config dataclass or an instance: its values are the
    defaults), nested ones under their prefixes, in field order."""
    instance = config() if isinstance(config, type) else config
    rows = []
    for spec_field in dataclasses.fields(instance):
        meta = spec_field.metadata.get(METADATA_KEY)
        value = getattr(instance, spec_field.name)
        field_path = path + (spec_field.name,)
        if isinstance(meta, ParameterSpec):
            rows.append(Parameter(prefix + (meta.name or spec_field.name), value, meta,
                                  field_path))
        elif isinstance(meta, Nested):
            if meta.switch is not None:
                is_off = value == meta.switch.off_value()
                rows.append(Parameter(meta.switch.name,
                                      meta.switch.off if is_off else meta.switch.on,
                                      _switch_spec(meta.switch), field_path + ('',)))
            rows.extend(parameter_table(_base(value, meta), prefix + meta.prefix, field_path))
    return tuple(rows)


def config_from_parameters(config_class: Type, values: Mapping, prefix: str = ''):
    """``config_class`` with the parameters ``values`` gives by full name, the defaults for the
    rest; names that are not its parameters are ignored (a parameters file also holds a node's
    other settings). A switch with a value that is neither on nor off raises
    ParameterValueError; a value the config refuses raises the config's own error (a
    ValueError naming the field)."""
    return _build(config_class(), values, prefix)


def _checked(name: str, given, default, spec: ParameterSpec):
    """``given`` as the field holds it (a tuple for an array), checked against the spec's range
    and choices as a node's descriptor checks it (a parameters file read without a node gets the
    same refusals)."""
    if isinstance(default, tuple):
        return tuple(given)
    if spec.low is not None:
        if isinstance(given, bool) or not isinstance(given, (int, float)):
            raise ParameterValueError(f'{name}: expected a number, got {given!r}')
        if not spec.low <= given <= spec.high:
            raise ParameterValueError(f'{name}: {given!r} is outside the allowed range '
                                      f'[{spec.low}, {spec.high}]')
    if spec.choices and given not in spec.choices:
        raise ParameterValueError(f'{name}: one of {spec.choices}, got {given!r}')
    return given


def _build_nested(instance, values: Mapping, prefix: str):
    """_build, a refusal naming its field under the prefix (e.g. 'supervisor.imu_timeout_s')
    unless it already does."""
    try:
        return _build(instance, values, prefix)
    except ValueError as err:
        if not prefix or str(err).startswith(prefix):
            raise
        raise ParameterValueError(f'{prefix}{err}') from None


def _build(instance, values: Mapping, prefix: str):
    changes = {}
    for spec_field in dataclasses.fields(instance):
        meta = spec_field.metadata.get(METADATA_KEY)
        value = getattr(instance, spec_field.name)
        if isinstance(meta, ParameterSpec):
            name = prefix + (meta.name or spec_field.name)
            if name in values:
                changes[spec_field.name] = _checked(name, values[name], value, meta)
        elif isinstance(meta, Nested):
            switch = meta.switch
            if switch is not None:
                is_off = value == switch.off_value()
                state = values.get(switch.name, switch.off if is_off else switch.on)
                if state not in (switch.on, switch.off):
                    raise ParameterValueError(f'{switch.name}: one of {(switch.on, switch.off)}'
                                              f', got {state!r}')
                if state == switch.off:
                    changes[spec_field.name] = switch.off_value()
                    continue
            changes[spec_field.name] = _build_nested(_base(value, meta), values,
                                                     prefix + meta.prefix)
    return dataclasses.replace(instance, **changes) if changes else instance


def parameter_values(config_class: Type, values: Mapping, prefix: str = '') -> dict:
    """Every parameter of ``config_class`` by full name: the value ``values`` gives (checked as
    config_from_parameters checks it), else the default. What a node with these parameters
    runs with, for code that reads a parameters file by key (a closed loop mirroring a node)."""
    config = config_from_parameters(config_class, values, prefix)
    return {row.name: row.default for row in parameter_table(config, prefix)}
