"""ROS parameters <-> frozen config dataclasses.

`declare_config(node, "hlc", HLCConfig, on_change)` declares one parameter per field (`hlc.kb`,
...), with a ParameterDescriptor carrying the unit, the doc and the allowed range from the
field's `spec(...)` metadata, then validates the values through `schema.build`, so a bad value
stops the node with the same ConfigError message as `pbn simulate`.

At run time (`ros2 param set`, the /<node>/set_parameters service) a field marked
`spec(live=True)` of a section declared with `on_change` may change: ONE
`add_on_set_parameters_callback` per node (`LiveSections`) validates the whole new section
through `schema.build` (the same ranges and cross-field checks as a config file; a refusal's
reason is the ConfigError message) and hands the new config to `on_change` (the node's stepper,
which applies it at its next step, pbn_interfaces_py.live); rclpy then publishes the change on
/parameter_events, which `pbn run --record` records. Every other parameter is read-only: a set is
refused with a reason that says why (pbn_interfaces_py.live.READ_ONLY_WHY), never ignored. (The
descriptors of read-only parameters say so in their text rather than with `read_only`, since
rclpy's own refusal of those could not say why.)

Tuples of numbers are double arrays; tuples of dataclasses (the disturbance terms) travel as one
YAML string (`disturbance.terms_yaml`). `params_for(section, config)` is the inverse, for
writing a params file.
"""

from __future__ import annotations

import array
import dataclasses
import typing
from typing import Callable

import yaml

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.live import READ_ONLY_WHY, applied_line, changes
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


def declare_config(node, section: str, cls, on_change: Callable | None = None):
    """Declare `section.*` parameters on an rclpy node and return the validated config.

    on_change(new config): called with each validated change of the section's live fields at run
    time; without it every parameter of the section is read-only."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    live = LiveSections.of(node)
    hints = typing.get_type_hints(cls)
    defaults = cls()
    data, names = {}, {}
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        tp = hints[f.name]
        default = getattr(defaults, f.name)
        writable = on_change is not None and bool(md.get("live"))
        desc = ParameterDescriptor(description=(md.get("doc") or f.name) + (f" [{md['unit']}]" if md.get("unit") else "")
                                   + ("" if writable else " (read-only at run time)"),
                                   additional_constraints=(f"allowed: {describe_range(md)}" if md else "")
                                   + ("; live: takes effect at the next step" if writable else "; read-only"))
        if _is_struct_tuple(tp):
            name = f"{section}.{f.name}_yaml"
            val = node.declare_parameter(name, yaml.safe_dump(to_dict(default), sort_keys=False), desc).value
            data[f.name] = yaml.safe_load(val) or []
            names[name] = (f.name, False)
            continue
        name = f"{section}.{f.name}"
        # the numeric range on the descriptor of a read-only parameter; a live one's is checked by
        # the callback (schema.build), so an out-of-range set is refused with the config's message
        # (rclpy's own range check runs first and has its own; the range is in the text either way)
        ranged = not writable and md.get("lo") is not None and md.get("hi") is not None
        if tp is float and ranged:
            desc.floating_point_range = [FloatingPointRange(from_value=float(md["lo"]), to_value=float(md["hi"]))]
        if tp is int and ranged:
            desc.integer_range = [IntegerRange(from_value=int(md["lo"]), to_value=int(md["hi"]))]
        if isinstance(default, tuple):
            default = [float(x) for x in default]
        data[f.name] = _plain(node.declare_parameter(name, default, desc).value)
        names[name] = (f.name, writable)
    cfg = build(cls, data, section)
    live.add(section, cls, cfg, names, on_change)
    return cfg


LOCKED_WHY = ("this run locks its gains (graph.live_gains: false, e.g. a rig whose domain others can "
              "reach): set them in the config and start the run again")


def live_if(node, step, on_change: Callable) -> Callable | None:
    """`on_change` when the run lets gains change at run time (step.live_gains, from
    graph.live_gains), else None: the section is then read-only like every other, and a set
    is refused saying that the run locks its gains."""
    if step.live_gains:
        return on_change
    LiveSections.of(node).locked = LOCKED_WHY
    return None


def _plain(v):
    """A parameter value as build takes it (rclpy gives double arrays as array.array)."""
    return list(v) if isinstance(v, (array.array, tuple)) else v


class LiveSections:
    """The one on-set-parameters callback of a node and the sections it guards.

    A set naming a parameter of a declared section is refused unless the field is live and the
    section has an `on_change`; the new values are merged into the section's current config and
    validated through `schema.build` as a whole; on success each changed section's new config goes
    to its `on_change` and the change is logged (old -> new). Names of no declared section (another
    declaration in progress, a parameter of the node's own) pass untouched."""

    ATTR = "_pbn_live_sections"

    def __init__(self, node):
        self.node = node
        self.sections: dict[str, dict] = {}
        self.owner: dict[str, str] = {}  # parameter name -> section
        self.locked = ""  # why live fields are read-only in this run (live_if), "" if they are not
        node.add_on_set_parameters_callback(self.on_set)

    @classmethod
    def of(cls, node) -> LiveSections:
        """The node's LiveSections, registered (with its callback) on first use."""
        live = getattr(node, cls.ATTR, None)
        if live is None:
            live = cls(node)
            setattr(node, cls.ATTR, live)
        return live

    def add(self, section: str, cls, cfg, names: dict, on_change) -> None:
        self.sections[section] = {"cls": cls, "cfg": cfg, "names": names, "on_change": on_change}
        for name in names:
            self.owner[name] = section

    def on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult

        ok, reason, new = self.check(params)
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        for section, cfg in new.items():
            entry = self.sections[section]
            diff = changes(entry["cfg"], cfg)
            if not diff:
                continue  # the same values again: nothing to hand over
            try:
                entry["on_change"](cfg)
            except ConfigError as exc:  # the stepper's own guard (only live fields may change)
                return SetParametersResult(successful=False, reason=str(exc))
            entry["cfg"] = cfg
            text = ", ".join(f"{section}.{k} {a!r} -> {b!r}" for k, (a, b) in diff.items())
            self.node.get_logger().info(f"parameter change accepted: {text} (applied at the next step)")
        return SetParametersResult(successful=True)

    def check(self, params) -> tuple[bool, str, dict]:
        """(ok, reason, {section: new config}) for a list of rclpy Parameters."""
        updates: dict[str, dict] = {}
        for p in params:
            section = self.owner.get(p.name)
            if section is None:
                continue  # not a config section's parameter (or one being declared now)
            entry = self.sections[section]
            field, writable = entry["names"][p.name]
            if not writable:
                return False, f"{p.name} is read-only: {self._why(entry, field)}", {}
            updates.setdefault(section, {})[field] = _plain(p.value)
        new = {}
        for section, values in updates.items():
            entry = self.sections[section]
            try:
                new[section] = build(entry["cls"], {**to_dict(entry["cfg"]), **values}, section)
            except ConfigError as exc:
                return False, str(exc), {}
        return True, "", new

    def _why(self, entry: dict, field: str) -> str:
        live_field = any(f.name == field and f.metadata.get("live") for f in dataclasses.fields(entry["cls"]))
        if live_field and entry["on_change"] is None and self.locked:
            return self.locked
        if live_field and entry["on_change"] is None:
            return (f"node {self.node.get_name()} reads this section once and does not apply changes to it "
                    "(set it on the node that runs the controller)")
        return READ_ONLY_WHY


def applied_logger(node, section: str) -> Callable:
    """applied(ns, old, new) for a stepper's Handover: logs the change it took, with the record
    `pbn replay` reads from a bag's /rosout (pbn_interfaces_py.live.applied_line)."""
    return lambda ns, old, new: node.get_logger().info(applied_line(section, ns, old, new))
