"""ROS parameters <-> the cores' frozen-dataclass parameter objects.

Every field of a parameter dataclass (``FilterParams``, ``ReconfigParams``, ...) becomes one
ROS parameter ``<prefix>.<field>``, declared with a ``ParameterDescriptor`` whose description
comes from the class's numpydoc ``Attributes`` section; the default is the dataclass default.
Every parameter is declared ``read_only``: the nodes read their parameters once, at start-up, so
a later ``ros2 param set`` is refused (with rclpy's reason) instead of silently doing nothing.
Nested tuples (e.g. ``birth_means``) travel flattened as a double array and are reshaped by
the default's shape. The node builds the dataclass from the values it reads, so the
dataclass's own validation names the bad field.

This is the one piece of ROS-side glue shared by every node; it never runs inside a core.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Optional, Sequence

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, ParameterType


def _field_docs(cls: type) -> dict:
    """Map field name -> its description from the numpydoc ``Attributes`` section of ``cls``."""
    doc = cls.__doc__ or ''
    out, current, buf = {}, None, []
    in_attrs = False
    for line in doc.splitlines():
        stripped = line.strip()
        if stripped == 'Attributes':
            in_attrs = True
            continue
        if not in_attrs or set(stripped) == {'-'}:
            continue
        m = re.match(r'^(\w+(?:, \w+)*) :', stripped)
        if m and not line.startswith(' ' * 8):
            if current:
                for name in current:
                    out[name] = ' '.join(buf).strip()
            current, buf = m.group(1).split(', '), [stripped]
        elif current is not None:
            buf.append(stripped)
    if current:
        for name in current:
            out[name] = ' '.join(buf).strip()
    return out


def _ros_value(default: Any) -> tuple:
    """(ROS parameter value, ParameterType, shape or None) for a dataclass default."""
    if isinstance(default, bool):
        return default, ParameterType.PARAMETER_BOOL, None
    if isinstance(default, int):
        return default, ParameterType.PARAMETER_INTEGER, None
    if isinstance(default, float):
        return default, ParameterType.PARAMETER_DOUBLE, None
    if isinstance(default, str):
        return default, ParameterType.PARAMETER_STRING, None
    if isinstance(default, (tuple, list)):
        arr = np.asarray(default, dtype=float)
        return [float(v) for v in arr.reshape(-1)], ParameterType.PARAMETER_DOUBLE_ARRAY, arr.shape
    raise TypeError(f'unsupported parameter default {default!r}')


def declare_dataclass(node, cls: type, prefix: str, defaults: Optional[Any] = None) -> Any:
    """Declare one ROS parameter per field of ``cls`` and build an instance from their values.

    Parameters
    ----------
    node : rclpy.node.Node
        The node declaring the parameters.
    cls : type
        A frozen dataclass whose fields have defaults.
    prefix : str
        Parameter name prefix (``'filter'`` -> ``filter.p_detect``).
    defaults : instance of cls, optional
        Defaults to use instead of the class defaults.

    Fields whose default is ``None`` are declared as integers with ``-1`` meaning ``None``.
    Every parameter is read-only (the instance is built once). Raises ``ValueError`` (from the
    dataclass) naming the field when a value is invalid.
    """
    docs = _field_docs(cls)
    base = defaults if defaults is not None else cls()
    kwargs = {}
    for f in dataclasses.fields(cls):
        default = getattr(base, f.name)
        none_as_minus_one = default is None
        value, ptype, shape = _ros_value(-1 if none_as_minus_one else default)
        desc = docs.get(f.name, f.name)
        if none_as_minus_one:
            desc += ' (-1 = automatic)'
        descriptor = ParameterDescriptor(description=desc, type=ptype, read_only=True)
        read = node.declare_parameter(f'{prefix}.{f.name}', value, descriptor).value
        if none_as_minus_one:
            kwargs[f.name] = None if read is None or int(read) < 0 else int(read)
        elif shape is not None:
            arr = np.asarray(read, dtype=float)
            if arr.size != int(np.prod(shape)):
                raise ValueError(f'{prefix}.{f.name}: expected {int(np.prod(shape))} numbers, got {arr.size}')
            arr = arr.reshape(shape)
            kwargs[f.name] = tuple(tuple(r) for r in arr.tolist()) if arr.ndim == 2 else tuple(arr.tolist())
        else:
            kwargs[f.name] = read
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ValueError(f'{prefix}.{exc}') from None


def dataclass_to_parameters(obj: Any) -> dict:
    """Plain dict of ROS parameter values for a dataclass instance (for a params YAML file)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            out[f.name] = -1
        elif isinstance(v, (tuple, list)):
            out[f.name] = [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]
        elif isinstance(v, bool):
            out[f.name] = v
        elif isinstance(v, (int, np.integer)):
            out[f.name] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[f.name] = float(v)
        else:
            out[f.name] = v
    return out


def declare(node, name: str, default: Any, description: str, choices: Optional[Sequence[Any]] = None,
            read_only: bool = True, **ranges: Any) -> Any:
    """Declare a parameter with a descriptor and return its value.

    Parameters
    ----------
    node : rclpy.node.Node
        The node declaring the parameter.
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Default value (its type is the parameter's type).
    description : str
        The descriptor's description.
    choices : sequence, optional
        The allowed values (an enum): any other value is refused with a ``ValueError``.
    read_only : bool
        Declare it read-only (default): for a parameter the node reads once, at start-up, so a
        later set is refused by rclpy instead of being ignored. False only for a parameter the
        node reads again while it runs.
    **ranges
        ``integer_range=(lo, hi)`` or ``floating_point_range=(lo, hi)``, which become
        ``IntegerRange`` / ``FloatingPointRange`` in the descriptor (checked by rclpy).

    Raises
    ------
    ValueError
        If the value given to the node (a parameters file, ``-p``) is out of range, not one of
        ``choices`` or of the wrong type; the message names the parameter and the value.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange
    from rclpy.exceptions import ParameterException
    descriptor = ParameterDescriptor(description=description, read_only=bool(read_only))
    if 'integer_range' in ranges:
        lo, hi = ranges['integer_range']
        descriptor.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    if 'floating_point_range' in ranges:
        lo, hi = ranges['floating_point_range']
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException as exc:    # rclpy's message quotes the value and the range
        raise ValueError(f'{name}: {exc}') from None
    if choices is not None and value not in tuple(choices):
        raise ValueError(f"{name}: expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value
