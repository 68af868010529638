"""Message <-> plain data <-> YAML, in the shape the real ``ros2`` tool prints and reads.

The PyPI wheels lack rosidl_runtime_py, so this walks the generated classes directly:
``get_fields_and_field_types()`` gives the field order, ``SLOT_TYPES`` the rosidl type of
each field (nested message, bounded/unbounded sequence, fixed array, string, basic type).
Constants are class attributes, not fields, so they never appear in the output.
No rclpy import: usable from plain code and tests.
"""

from __future__ import annotations

import array
import importlib
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

import yaml
from rosidl_parser import definition as rosidl

from ros2_lite.errors import CliError

DEFAULT_TRUNCATE_LENGTH = 128  # the real `ros2 topic echo` default
_INT_RANGES = {
    'int8': (-(2**7), 2**7 - 1), 'uint8': (0, 2**8 - 1),
    'int16': (-(2**15), 2**15 - 1), 'uint16': (0, 2**16 - 1),
    'int32': (-(2**31), 2**31 - 1), 'uint32': (0, 2**32 - 1),
    'int64': (-(2**63), 2**63 - 1), 'uint64': (0, 2**64 - 1),
}
_FLOAT_TYPES = ('float', 'double', 'long double')


def is_message(value: object) -> bool:
    """True for instances of generated message classes (they carry SLOT_TYPES)."""
    return hasattr(type(value), 'SLOT_TYPES') and hasattr(value, 'get_fields_and_field_types')


def message_to_dict(msg: Any, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False) -> dict[str, Any]:
    """Convert a message to nested dicts/lists of plain Python values, in field order.

    no_arr/no_str (echo --no-arr/--no-str) put a '<sequence type: ...>' or
    '<string length: <N>>' placeholder where an array field or a string would be.
    """
    return {
        name: _plain(getattr(msg, name), truncate_length, no_arr, no_str, slot_type)
        for name, slot_type in zip(msg.get_fields_and_field_types(), type(msg).SLOT_TYPES,
                                   strict=True)
    }


def _slot_type_name(slot_type: Any) -> str:
    if isinstance(slot_type, rosidl.BasicType):
        return slot_type.typename
    if isinstance(slot_type, rosidl.AbstractWString):
        return 'wstring'
    if isinstance(slot_type, rosidl.AbstractString):
        return 'string'
    if isinstance(slot_type, rosidl.NamespacedType):
        return '/'.join(slot_type.namespaced_name())
    return 'unknown'


def array_placeholder(value: Any, slot_type: Any) -> str:
    """What --no-arr prints instead of an array field (the real tool's wording)."""
    item = _slot_type_name(slot_type.value_type)
    if isinstance(slot_type, rosidl.Array):
        return f'<array type: {item}[{slot_type.size}]>'
    if isinstance(slot_type, rosidl.BoundedSequence):
        return f'<sequence type: {item}[{slot_type.maximum_size}], length: {len(value)}>'
    return f'<sequence type: {item}, length: {len(value)}>'


def _numpy() -> Any:
    """numpy if something imported it (generated classes with fixed arrays do), else None.

    Only then can a value be a numpy array or scalar; not importing numpy ourselves saves
    every CLI call its import time.
    """
    return sys.modules.get('numpy')


def _is_array(value: Any) -> bool:
    if isinstance(value, (list, tuple, array.array)):
        return True
    np = _numpy()
    return np is not None and isinstance(value, np.ndarray)


def _numpy_scalar(value: Any) -> bool:
    np = _numpy()
    return np is not None and isinstance(value, np.generic)


def _plain(value: Any, truncate_length: int | None, no_arr: bool = False,
           no_str: bool = False, slot_type: Any = None) -> Any:
    if is_message(value):
        return message_to_dict(value, truncate_length, no_arr, no_str)
    if no_arr and isinstance(slot_type, rosidl.AbstractNestedType) and (
            _is_array(value) or isinstance(value, bytes)):
        return array_placeholder(value, slot_type)
    if isinstance(value, bytes):  # a single `byte`/`octet` value
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if _is_array(value):
        items = list(value)
        cut = truncate_length is not None and len(items) > truncate_length
        if cut:
            items = items[:truncate_length]
        plain = [_plain(item, truncate_length, no_arr, no_str) for item in items]
        return [*plain, '...'] if cut else plain
    if _numpy_scalar(value):
        return value.item()
    return value


def to_yaml(data: Any) -> str:
    """Block-style YAML like the real tool: nested maps indented, lists as '- ' items."""
    return yaml.safe_dump(
        data, sort_keys=False, allow_unicode=True, default_flow_style=False, width=sys.maxsize
    )


def message_to_yaml(msg: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
                    no_arr: bool = False, no_str: bool = False) -> str:
    """YAML text of one message (no '---' separator)."""
    return to_yaml(message_to_dict(msg, truncate_length, no_arr, no_str))


def message_to_csv(msg: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
                   no_arr: bool = False, no_str: bool = False) -> str:
    """One line for `echo --csv`: every leaf value in field order, nested ones flattened.

    Same shape as the real tool: arrays expand to their items, booleans print as
    True/False, a cut array or string ends in '...'; byte values print as integers.
    """
    return ','.join(
        _csv_value(getattr(msg, name), slot_type, truncate_length, no_arr, no_str)
        for name, slot_type in zip(msg.get_fields_and_field_types(), type(msg).SLOT_TYPES,
                                   strict=True)
    )


def _csv_value(value: Any, slot_type: Any, truncate_length: int | None, no_arr: bool,
               no_str: bool) -> str:
    if is_message(value):
        return message_to_csv(value, truncate_length, no_arr, no_str)
    if isinstance(value, bytes) and len(value) == 1 and not isinstance(
            slot_type, rosidl.AbstractNestedType):
        return str(value[0])
    if _is_array(value) or isinstance(value, bytes):
        if no_arr and isinstance(slot_type, rosidl.AbstractNestedType):
            return array_placeholder(value, slot_type)
        parts = []
        for i, item in enumerate(value):
            if truncate_length is not None and i >= truncate_length:
                parts.append('...')
                break
            parts.append(_csv_value(item, None, truncate_length, no_arr, no_str))
        return ','.join(parts)
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if _numpy_scalar(value):
        return str(value.item())
    return str(value)


def value_to_text(value: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH) -> str:
    """Text for `echo --field`: YAML for messages and sequences, str() for scalars."""
    plain = _plain(value, truncate_length)
    if isinstance(plain, (dict, list)):
        return to_yaml(plain)
    return f'{plain}\n'


def get_field(msg: Any, dotted: str) -> Any:
    """Follow 'a.b.c' into a message; CliError naming the missing part."""
    value = msg
    for part in dotted.split('.'):
        if not is_message(value) or part not in value.get_fields_and_field_types():
            raise CliError(f"invalid field '{dotted}': no field '{part}'")
        value = getattr(value, part)
    return value


def parse_yaml_values(text: str | None) -> dict[str, Any]:
    """Parse the YAML argument of pub/call; it must be a mapping (or empty)."""
    if text is None or not text.strip():
        return {}
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        detail = ' '.join(str(exc).split())
        raise CliError(f'the passed value is not valid YAML: {detail}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CliError(f"the passed value must be a YAML mapping like '{{field: value}}', "
                       f'got {type(data).__name__}')
    return data


def fill_message(
    msg: Any, values: Mapping[str, Any], now_ns: Callable[[], int] = time.time_ns,
    path: str = '',
) -> Any:
    """Set fields of msg from a dict (as YAML gives it); returns msg.

    'now' for a builtin_interfaces/Time and 'auto' for a std_msgs/Header use now_ns(), like
    the real tool. Raises CliError naming the field on unknown names and wrong values.
    """
    fields = list(msg.get_fields_and_field_types())
    slot_types = dict(zip(fields, type(msg).SLOT_TYPES, strict=True))
    for name, raw in values.items():
        where = f'{path}{name}'
        if name not in slot_types:
            known = ', '.join(fields) or '(none)'
            raise CliError(f"'{_type_label(msg)}' has no field '{where}' (fields: {known})")
        value = _coerce(slot_types[name], raw, where, now_ns)
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            detail = ' '.join(str(exc).split()) or 'rejected'
            raise CliError(f"invalid value for field '{where}': {detail}") from None
    return msg


def message_from_values(
    cls: type, values: Mapping[str, Any], now_ns: Callable[[], int] = time.time_ns
) -> Any:
    """A new cls instance filled from values."""
    return fill_message(cls(), values, now_ns)


def _type_label(msg: Any) -> str:
    parts = type(msg).__module__.split('.')
    return f'{parts[0]}/{parts[1]}/{type(msg).__name__}' if len(parts) > 1 else type(msg).__name__


def _nested_class(slot_type: rosidl.NamespacedType) -> type:
    module = importlib.import_module('.'.join(slot_type.namespaces))
    return getattr(module, slot_type.name)


def _coerce(slot_type: Any, raw: Any, where: str, now_ns: Callable[[], int]) -> Any:
    if isinstance(slot_type, rosidl.NamespacedType):
        return _coerce_message(slot_type, raw, where, now_ns)
    if isinstance(slot_type, rosidl.AbstractNestedType):
        if isinstance(raw, (bytes, bytearray)):
            raw = list(raw)
        if not isinstance(raw, list):
            raise CliError(f"invalid value for field '{where}': expected a list, got {raw!r}")
        if isinstance(slot_type, rosidl.Array) and len(raw) != slot_type.size:
            raise CliError(f"invalid value for field '{where}': expected exactly "
                           f'{slot_type.size} items, got {len(raw)}')
        if isinstance(slot_type, rosidl.BoundedSequence) and len(raw) > slot_type.maximum_size:
            raise CliError(f"invalid value for field '{where}': at most "
                           f'{slot_type.maximum_size} items, got {len(raw)}')
        return [
            _coerce(slot_type.value_type, item, f'{where}[{i}]', now_ns)
            for i, item in enumerate(raw)
        ]
    if isinstance(slot_type, rosidl.AbstractGenericString):
        if isinstance(raw, (dict, list)) or raw is None:
            raise CliError(f"invalid value for field '{where}': expected a string, got {raw!r}")
        return raw if isinstance(raw, str) else str(raw)
    if isinstance(slot_type, rosidl.BasicType):
        return _coerce_basic(slot_type.typename, raw, where)
    raise CliError(f"field '{where}' has an unsupported type")


def _coerce_message(
    slot_type: rosidl.NamespacedType, raw: Any, where: str, now_ns: Callable[[], int]
) -> Any:
    cls = _nested_class(slot_type)
    full = '/'.join([*slot_type.namespaces, slot_type.name])
    if raw == 'now' and full == 'builtin_interfaces/msg/Time':
        sec, nanosec = divmod(now_ns(), 10**9)
        return cls(sec=sec, nanosec=nanosec)
    if raw == 'auto' and full == 'std_msgs/msg/Header':
        raw = {'stamp': 'now'}
    if raw is None:
        return cls()
    if not isinstance(raw, dict):
        raise CliError(f"invalid value for field '{where}': expected a mapping for {full}, "
                       f'got {raw!r}')
    return fill_message(cls(), raw, now_ns, f'{where}.')


def _coerce_basic(typename: str, raw: Any, where: str) -> Any:
    def bad(expected: str) -> CliError:
        return CliError(f"invalid value for field '{where}': expected {expected}, got {raw!r}")

    if typename == 'boolean':
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, int) and raw in (0, 1):
            return bool(raw)
        raise bad('true or false')
    if typename in _FLOAT_TYPES:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise bad('a number')
        return float(raw)
    if typename == 'octet':
        if isinstance(raw, (bytes, bytearray)) and len(raw) == 1:
            return bytes(raw)
        if isinstance(raw, int) and not isinstance(raw, bool) and 0 <= raw <= 255:
            return bytes([raw])
        raise bad('a byte value 0..255')
    if typename in ('char', 'wchar'):
        if isinstance(raw, str) and len(raw) == 1:
            return raw
        if isinstance(raw, int) and not isinstance(raw, bool) and 0 <= raw < 0x110000:
            return chr(raw)
        raise bad('a single character')
    if typename in _INT_RANGES:
        if isinstance(raw, float) and raw.is_integer():
            raw = int(raw)
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise bad(f'an integer ({typename})')
        low, high = _INT_RANGES[typename]
        if not low <= raw <= high:
            raise bad(f'an integer in [{low}, {high}] ({typename})')
        return raw
    raise CliError(f"field '{where}' has an unsupported type '{typename}'")
