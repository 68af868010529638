"""The `ros2` entry point: argparse tree, dispatch, and the no-traceback error policy.

Every failure a user can cause (unknown command, type, topic, bad YAML, missing bag) ends
as one line on stderr and exit status 1 (2 for command-line syntax, like argparse).
Set ROS2_LITE_DEBUG=1 to get the traceback of an unexpected error instead.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from ros2_lite.errors import CliError

DESCRIPTION = ('ros2 is an extensible command-line tool for ROS 2. This is ros2_lite, the '
               'subset for the PyPI-wheels install (topic, node, service, param, interface, '
               'bag).')


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (usage only on -h)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} -h')\n")


def _register_interface(subparsers: Any) -> None:
    interface = subparsers.add_parser('interface', help='Show information about ROS interfaces')
    verbs = interface.add_subparsers(title='Commands', metavar='<command>', dest='verb')
    p = verbs.add_parser('show', help='Output the interface definition')
    comments = p.add_mutually_exclusive_group()
    comments.add_argument('--all-comments', action='store_true',
                          help='Show all comments, including for nested interface definitions')
    comments.add_argument('--no-comments', action='store_true',
                          help='Show no comments or whitespace')
    p.add_argument('type', help="Interface type, e.g. 'help_msgs/msg/HelpOffer' or "
                   "'std_srvs/srv/SetBool' ('-' reads it from stdin)")
    p.set_defaults(func=cmd_interface_show)

    p = verbs.add_parser('list', help='List all interface types available')
    only = p.add_mutually_exclusive_group()
    only.add_argument('-m', '--only-msgs', action='store_true', help='Print out only the messages')
    only.add_argument('-s', '--only-srvs', action='store_true', help='Print out only the services')
    only.add_argument('-a', '--only-actions', action='store_true',
                      help='Print out only the actions')
    p.set_defaults(func=cmd_interface_list)

    p = verbs.add_parser('package', help='Output a list of available interface types within '
                                         'one package')
    p.add_argument('package_name', help="Name of the ROS package (e.g. 'std_msgs')")
    p.set_defaults(func=cmd_interface_package)

    p = verbs.add_parser('packages', help='Output a list of packages that provide interfaces')
    p.set_defaults(func=cmd_interface_packages)


def cmd_interface_list(args: argparse.Namespace) -> int:
    """Every installed interface, grouped by kind."""
    from ros2_lite.interface import list_text

    kinds = (('msg',) if args.only_msgs else ('srv',) if args.only_srvs
             else ('action',) if args.only_actions else ('msg', 'srv', 'action'))
    sys.stdout.write(list_text(kinds))
    return 0


def cmd_interface_package(args: argparse.Namespace) -> int:
    """'pkg/kind/Type' of every interface of one package."""
    from ros2_lite.interface import package_interfaces

    for name in package_interfaces(args.package_name):
        print(f'{args.package_name}/{name}')
    return 0


def cmd_interface_packages(_args: argparse.Namespace) -> int:
    """Names of the packages that provide interfaces."""
    from ros2_lite.interface import interface_packages

    for name in interface_packages():
        print(name)
    return 0


def cmd_interface_show(args: argparse.Namespace) -> int:
    """Print the .msg/.srv definition with nested types expanded."""
    from ros2_lite.interface import show_text

    name = sys.stdin.readline().strip() if args.type == '-' else args.type
    if not name:
        raise CliError('no interface type given')
    text = show_text(name, show_comments=args.all_comments or not args.no_comments,
                     show_nested_comments=args.all_comments)
    sys.stdout.write(text)
    return 0


def _register_bag(subparsers: Any) -> None:
    bag = subparsers.add_parser('bag', help='Various rosbag related sub-commands')
    verbs = bag.add_subparsers(title='Commands', metavar='<command>', dest='verb')

    p = verbs.add_parser('record', help='Record ROS data to a bag')
    p.add_argument('topics', nargs='*', help='List of topics to record')
    p.add_argument('--topics', dest='topics_option', nargs='+', default=[],
                   help='List of topics to record (same as the positional list)')
    p.add_argument('-a', '--all', '--all-topics', dest='all', action='store_true',
                   help='Record all topics')
    p.add_argument('-e', '--regex', default=None, help='Record topics matching this regex')
    p.add_argument('-x', '--exclude-regex', '--exclude', dest='exclude', default=None,
                   help='Exclude topics matching this regex')
    p.add_argument('--include-hidden-topics', action='store_true')
    p.add_argument('-o', '--output', default=None,
                   help='Destination of the bagfile (default: rosbag2_<date>-<time>)')
    p.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='Storage identifier (default: mcap)')
    p.add_argument('-p', '--polling-interval', type=int, default=100,
                   help='Milliseconds between checks for new topics (default: 100)')
    p.add_argument('--max-duration', type=float, default=None,
                   help='Stop recording after this many seconds (ros2_lite extension)')
    p.add_argument('--known-topics', default=None, metavar='FILE',
                   help="'TOPIC TYPE' lines: those of them that are selected are subscribed "
                        'at once, before discovery, so their first volatile messages are '
                        'recorded (ros2_lite extension; e.g. the fleet\'s protocol topics)')
    p.set_defaults(func=cmd_bag_record)

    p = verbs.add_parser('info', help='Print information about a bag to the screen')
    p.add_argument('bag_path', help='Bag to open (directory, or a .mcap/.db3 file)')
    p.add_argument('-t', '--topic-name', action='store_true', help='Only display topic names')
    p.set_defaults(func=cmd_bag_info)

    p = verbs.add_parser('play', help='Play back ROS data from a bag')
    p.add_argument('bag_path', help='Bag to open')
    p.add_argument('-r', '--rate', type=float, default=1.0, help='Rate at which to play back')
    p.add_argument('-l', '--loop', action='store_true', help='Enables loop playback')
    p.add_argument('--topics', nargs='+', default=None, help='Topics to replay')
    p.add_argument('-e', '--regex', default=None,
                   help='Replay only topics matching this regular expression')
    p.add_argument('-x', '--exclude-regex', default=None,
                   help='Do not replay topics matching this regular expression')
    p.add_argument('--exclude-topics', nargs='+', default=[],
                   help='Topics not to replay')
    p.add_argument('-m', '--remap', nargs='+', default=[], metavar='FROM:=TO',
                   help='Topics to remap: old_topic:=new_topic (several separated by spaces)')
    p.add_argument('-p', '--start-paused', action='store_true',
                   help='Start paused; resume with the space key or '
                        "'ros2 service call /rosbag2_player/resume std_srvs/srv/Empty'")
    p.add_argument('--disable-keyboard-controls', action='store_true',
                   help='Disable the keyboard controls (space: pause/resume)')
    p.add_argument('--start-offset', type=float, default=0.0,
                   help='Start the playback this many seconds into the bag')
    p.add_argument('-d', '--delay', type=float, default=0.0,
                   help='Sleep this many seconds before play (each loop)')
    p.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0,
                   help='Publish the bag time on /clock at this frequency (default 40 Hz)')
    p.add_argument('--wait-for-subscribers', type=float, default=4.0, metavar='SECONDS',
                   help='Wait up to this long for subscribers to match before the first '
                        'message (ros2_lite extension; default: %(default)s, 0: no wait)')
    p.add_argument('--min-subscribers', type=int, default=0, metavar='N',
                   help='Within that wait, start once every played topic has N matched '
                        'subscribers (ros2_lite extension; default 0: once matches settle)')
    p.set_defaults(func=cmd_bag_play)


def cmd_bag_record(args: argparse.Namespace) -> int:
    """Record until Ctrl-C; the bag is closed properly on SIGINT/SIGTERM."""
    import datetime

    from ros2_lite.bag_ros import read_known_topics, record
    from ros2_lite.session import Session

    output = args.output or datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    if os.path.exists(output):
        raise CliError(f"output folder '{output}' already exists")
    if args.polling_interval <= 0:
        raise CliError('--polling-interval must be > 0')
    known = read_known_topics(args.known_topics) if args.known_topics else None
    with Session('rosbag2_recorder', hidden=False, enable_rosout=True) as session:
        record(output, [*args.topics, *args.topics_option], storage=args.storage,
               all_topics=args.all, regex=args.regex, exclude=args.exclude,
               include_hidden=args.include_hidden_topics,
               polling_interval=args.polling_interval / 1000.0, session=session,
               duration=args.max_duration, known_topics=known)
    return 0


def cmd_bag_info(args: argparse.Namespace) -> int:
    """Print the summary of a bag."""
    from ros2_lite.bag import format_info, format_topic_names, read_info

    info = read_info(args.bag_path)
    sys.stdout.write(format_topic_names(info) if args.topic_name else format_info(info))
    return 0


def cmd_bag_play(args: argparse.Namespace) -> int:
    """Replay a bag with its recorded timing."""
    from ros2_lite.bag import read_info
    from ros2_lite.bag_ros import parse_remaps, play
    from ros2_lite.session import Session

    read_info(args.bag_path)  # a missing or broken bag fails before ROS starts
    remaps = parse_remaps(args.remap)
    with Session('rosbag2_player', hidden=False, enable_rosout=True) as session:
        play(args.bag_path, rate=args.rate, loop=args.loop, topics=args.topics,
             start_offset=args.start_offset, delay=args.delay, clock_hz=args.clock,
             wait_for_subscribers=args.wait_for_subscribers, node=session.node,
             should_stop=lambda: session.stop_requested, regex=args.regex,
             exclude_regex=args.exclude_regex, exclude_topics=args.exclude_topics,
             remap=remaps, start_paused=args.start_paused, spin=session.spin_once,
             controls=True, keyboard=not args.disable_keyboard_controls,
             min_subscribers=args.min_subscribers)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The whole command tree (the rclpy-using modules load lazily per verb)."""
    from ros2_lite import graph, param, topic

    parser = _Parser(prog='ros2', description=DESCRIPTION)
    commands = parser.add_subparsers(
        title='Commands', metavar='<command>', dest='command', parser_class=_Parser)
    topic.register(commands)
    graph.register(commands)
    param.register(commands)
    _register_interface(commands)
    _register_bag(commands)
    parser.epilog = "Call 'ros2 <command> -h' for more detailed usage."
    return parser


def _one_line(text: str) -> str:
    return ' '.join(str(text).split())


def find_real_ros2() -> str | None:
    """Path of a real ros2cli `ros2` on PATH other than this one (a sourced ROS install)."""
    this = os.path.realpath(sys.argv[0]) if sys.argv and sys.argv[0] else ''
    for folder in os.environ.get('PATH', '').split(os.pathsep):
        candidate = os.path.join(folder, 'ros2')
        if not os.path.isfile(candidate) or os.path.realpath(candidate) == this:
            continue
        try:
            with open(candidate, 'rb') as handle:
                head = handle.read(4096)
        except OSError:
            continue
        if b'ros2cli' in head and b'ros2_lite' not in head:
            return candidate
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Console-script entry point; returns the exit status.

    Run as the `ros2` command while a real ROS 2 (ros2cli) is on PATH too, the real one
    takes over (set ROS2_LITE_FORCE=1 to keep this one).
    """
    if argv is None and not os.environ.get('ROS2_LITE_FORCE'):
        real = find_real_ros2()
        if real is not None:
            os.execv(real, [real, *sys.argv[1:]])
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = 'ros2 ' + ' '.join(a for a in argv[:2] if not a.startswith('-'))
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, 'func', None) is None:
            _print_command_help(parser, argv)
            return 0
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f'{prog.strip()}: error: {_one_line(exc)}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `ros2 topic echo /x | head`
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 0
    except Exception as exc:  # noqa: BLE001 - the no-traceback promise of the CLI
        if os.environ.get('ROS2_LITE_DEBUG'):
            raise
        print(f'{prog.strip()}: error: {type(exc).__name__}: {_one_line(exc)}',
              file=sys.stderr)
        return 1


def _print_command_help(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """`ros2` or `ros2 topic` without a verb: the help of that level, like the real tool."""
    words = [a for a in argv if not a.startswith('-')]
    if not words:
        parser.print_help()
        return
    for action in parser._actions:  # noqa: SLF001 - argparse offers no public lookup
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            sub = action.choices.get(words[0])
            if sub is not None:
                sub.print_help()
                print(f"\nCall 'ros2 {words[0]} <command> -h' for more detailed usage.")
                return
    parser.print_help()


if __name__ == '__main__':
    sys.exit(main())
