"""ROS parameters <-> frozen config dataclasses.

`declare_config(node, "hlc", HLCConfig)` declares one parameter per field (`hlc.kb`, ...), with
a ParameterDescriptor carrying the unit, the doc and the allowed range from the field's
`spec(...)` metadata, then validates the values through `schema.build`, so a bad value stops
the node with the same ConfigError message as `pbn simulate`. They are read-only: a node reads
its config once, so `ros2 param set` (or an outsider on the domain) is refused, not ignored. Tuples of numbers are double
arrays; tuples of dataclasses (the disturbance terms) travel as one YAML string
(`disturbance.terms_yaml`). `params_for(section, config)` is the inverse, for writing a
params file.
"""

from __future__ import annotations

import dataclasses
import typing

import yaml

from pbn_interfaces_py.schema import build, describe_range, to_dict


def _is_struct_tuple(tp) -> bool:
    return typing.get_origin(tp) is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0])


def params_for(section: str, cfg) -> dict:
    """{param name: value} for one config section (inverse of declare_config)."""
    hints = typing.get_type_hints(type(cfg))
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if _is_struct_tuple(hints[f.name]):
            out[f"{section}.{f.name}_yaml"] = yaml.safe_dump(to_dict(v), sort_keys=False)
        elif isinstance(v, tuple):
            out[f"{section}.{f.name}"] = [float(x) for x in v]
        else:
            out[f"{section}.{f.name}"] = v
    return out


def declare_config(node, section: str, cls):
    """Declare `section.*` parameters on an rclpy node and return the validated config."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    hints = typing.get_type_hints(cls)
    defaults = cls()
    data = {}
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        tp = hints[f.name]
        default = getattr(defaults, f.name)
        # read-only: the node reads its config once, so a change at run time would be a silent
        # no-op (or, on the last-line limits, an outsider's way around them): refused instead
        desc = ParameterDescriptor(description=(md.get("doc") or f.name) + (f" [{md['unit']}]" if md.get("unit") else ""),
                                   additional_constraints=f"allowed: {describe_range(md)}" if md else "",
                                   read_only=True)
        if _is_struct_tuple(tp):
            name = f"{section}.{f.name}_yaml"
            val = node.declare_parameter(name, yaml.safe_dump(to_dict(default), sort_keys=False), desc).value
            data[f.name] = yaml.safe_load(val) or []
            continue
        name = f"{section}.{f.name}"
        if tp is float and md.get("lo") is not None and md.get("hi") is not None:
            desc.floating_point_range = [FloatingPointRange(from_value=float(md["lo"]), to_value=float(md["hi"]))]
        if tp is int and md.get("lo") is not None and md.get("hi") is not None:
            desc.integer_range = [IntegerRange(from_value=int(md["lo"]), to_value=int(md["hi"]))]
        if isinstance(default, tuple):
            default = [float(x) for x in default]
        data[f.name] = node.declare_parameter(name, default, desc).value
    return build(cls, data, section)
