"""`ros2 interface show|list|package|packages`: installed interfaces, from the ament index.

`show` prints the installed .msg/.srv text, nested types expanded with tabs.

Like the real tool: top-level lines are printed as written (comments, blank lines);
every field whose type is another message is followed by that message's fields, one tab
deeper, without comments unless asked. Files are found through the ament index, so both
the venv (AMENT_PREFIX_PATH) and the sourced workspace install are searched.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from ament_index_python import get_resource, get_resources
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from ros2_lite.errors import CliError
from ros2_lite.typenames import KINDS, split_type_name

_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
    # rosidl also accepts these deprecated spellings
    'time', 'duration',
})
SEPARATORS = ('---',)


def find_interface_file(name: str) -> tuple[Path, str]:
    """Path of the .msg/.srv/.action file of name and its three-part name.

    For a two-part name ('pkg/Type') msg, then srv, then action is tried.
    """
    pkg, kind, typ = split_type_name(name)
    explicit = len(name.strip().replace('.', '/').split('/')) == 3
    try:
        share = Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, ValueError):
        raise CliError(f"unknown package '{pkg}'") from None
    for sub in (kind,) if explicit else KINDS:
        path = share / sub / f'{typ}.{sub}'
        if path.is_file():
            return path, f'{pkg}/{sub}/{typ}'
    raise CliError(f"unknown interface '{name}' (not in {share})")


def split_comment(line: str) -> tuple[str, str | None]:
    """(code, comment) of one definition line; '#' inside quotes does not start a comment."""
    quote: str | None = None
    for i, char in enumerate(line):
        if quote:
            if char == quote:
                quote = None
        elif char in '"\'':
            quote = char
        elif char == '#':
            return line[:i].rstrip(), line[i + 1:]
    return line.rstrip(), None


def nested_type(code: str, pkg: str) -> str | None:
    """'pkg/msg/Type' when the line declares a field of message type, else None."""
    tokens = code.split()
    if len(tokens) < 2:
        return None
    base = tokens[0].split('[', 1)[0].split('<=', 1)[0]
    if base in _PRIMITIVES:
        return None
    if base == 'Header':
        return 'std_msgs/msg/Header'
    if '/' in base:
        ref_pkg, _, ref_type = base.rpartition('/')
        return f"{ref_pkg.split('/', 1)[0]}/msg/{ref_type}"
    return f'{pkg}/msg/{base}'


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding='utf-8').splitlines()


def show_lines(
    name: str, show_comments: bool = True, show_nested_comments: bool = False,
    _indent: int = 0, _seen: tuple[str, ...] = (),
) -> Iterator[str]:
    """Lines of `ros2 interface show NAME`; CliError for unknown interfaces."""
    path, full = find_interface_file(name)
    pkg = full.split('/', 1)[0]
    if full in _seen:  # a recursive definition would never end; rosidl forbids it anyway
        return
    prefix = '\t' * _indent
    for raw in _lines(path):
        raw = raw.rstrip()
        code, _ = split_comment(raw)
        if raw.strip() in SEPARATORS:
            yield f'{prefix}{raw.strip()}'
            continue
        if show_comments:
            yield f'{prefix}{raw}' if raw else ''
        elif code.strip():
            yield f'{prefix}{code.strip()}'
        if not code.strip():
            continue
        sub = nested_type(code, pkg)
        if sub is not None:
            yield from show_lines(
                sub, show_nested_comments, show_nested_comments, _indent + 1, (*_seen, full)
            )


def show_text(name: str, show_comments: bool = True, show_nested_comments: bool = False) -> str:
    """Whole text of `ros2 interface show` with a trailing newline."""
    return ''.join(f'{line}\n' for line in show_lines(name, show_comments, show_nested_comments))


def package_interfaces(package: str) -> list[str]:
    """Sorted 'msg/Type', 'srv/Type', 'action/Type' names a package registered."""
    try:
        listing, _prefix = get_resource('rosidl_interfaces', package)
    except LookupError:
        raise CliError(f"Unknown package '{package}'") from None
    names = set()
    for entry in listing.split():
        folder, _, file_name = entry.partition('/')
        stem, dot, _ext = file_name.rpartition('.')
        if folder in KINDS and dot and stem:
            names.add(f'{folder}/{stem}')
    return sorted(names)


def interface_packages() -> list[str]:
    """Packages that registered interfaces (venv and sourced workspaces), sorted."""
    return sorted(get_resources('rosidl_interfaces'))


def list_text(kinds: tuple[str, ...] = KINDS) -> str:
    """`ros2 interface list`: 'Messages:', 'Services:', 'Actions:' with indented names."""
    titles = {'msg': 'Messages:', 'srv': 'Services:', 'action': 'Actions:'}
    by_package = {pkg: package_interfaces(pkg) for pkg in interface_packages()}
    lines = []
    for kind in kinds:
        lines.append(titles[kind])
        for pkg, names in by_package.items():
            lines.extend(f'    {pkg}/{name}' for name in names if name.startswith(f'{kind}/'))
    return ''.join(f'{line}\n' for line in lines)
