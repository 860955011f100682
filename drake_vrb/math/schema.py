"""Checks of YAML loaded into parameter dataclasses: every key known, every value of its
type and finite, and each nested dataclass built again through its constructor."""

import dataclasses
import math
import types
import typing


def check_keys(data, schema, where, error=ValueError, prefix=""):
    """Raise ``error`` for unknown keys and values of the wrong type in the raw YAML ``data`` of
    a dataclass ``schema``, named with ``where`` (the file) and their full key path (Drake's own
    messages omit the path)."""
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            raise error(f"{where}: '{prefix.rstrip('.') or 'scenario'}': expected a mapping "
                                f"of {sorted(f.name for f in dataclasses.fields(schema))}, got {data!r}")
        hints = typing.get_type_hints(schema)
        known = sorted(f.name for f in dataclasses.fields(schema))
        for key, value in data.items():
            if key not in known:
                raise error(f"{where}: unknown key '{prefix}{key}'; expected one of {known}")
            check_keys(value, hints[key], where, error, f"{prefix}{key}.")
        return
    path = prefix.rstrip(".")
    origin = typing.get_origin(schema)
    if origin in (typing.Union, types.UnionType):  # X | None: null or an X
        return None if data is None else check_keys(data, typing.get_args(schema)[0], where, error, prefix)
    if origin is list:
        if not isinstance(data, list):
            raise error(f"{where}: '{path}': expected a list, got {data!r}")
        item = (typing.get_args(schema) or (None,))[0]
        for i, entry in enumerate(data):
            check_keys(entry, item, where, error, f"{path}[{i}].")
    elif origin is dict:
        if not isinstance(data, dict):
            raise error(f"{where}: '{path}': expected a mapping, got {data!r}")
        value_type = typing.get_args(schema)[1]
        for key, entry in data.items():
            check_keys(entry, value_type, where, error, f"{path}.{key}.")
    elif schema is float and (isinstance(data, bool) or not isinstance(data, (int, float))):
        raise error(f"{where}: '{path}': expected a number, got {data!r}")
    elif schema is int and (isinstance(data, bool) or not isinstance(data, int)):
        raise error(f"{where}: '{path}': expected an integer, got {data!r}")
    elif schema is str and not isinstance(data, str):
        raise error(f"{where}: '{path}': expected a string, got {data!r}")
    elif schema is bool and not isinstance(data, bool):
        raise error(f"{where}: '{path}': expected true or false, got {data!r}")


def revalidated(value):
    """A copy of a (nested) parameter dataclass built through its constructor again, so that
    its ``__post_init__`` checks values that yaml_load_typed assigned field by field."""
    if not dataclasses.is_dataclass(value):
        return value
    nested = {f.name: revalidated(getattr(value, f.name)) for f in dataclasses.fields(value)
              if dataclasses.is_dataclass(getattr(value, f.name))}
    return dataclasses.replace(value, **nested)


def check_finite(value, where, error=ValueError, path=""):
    """Raise ``error`` for a NaN or infinite float anywhere in the dataclass ``value``."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            check_finite(getattr(value, f.name), where, error, f"{path}.{f.name}" if path else f.name)
    elif isinstance(value, dict):
        for key, entry in value.items():
            check_finite(entry, where, error, f"{path}.{key}")
    elif isinstance(value, (list, tuple)):
        for i, entry in enumerate(value):
            check_finite(entry, where, error, f"{path}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise error(f"{where}: {path}: expected a finite number, got {value}")
