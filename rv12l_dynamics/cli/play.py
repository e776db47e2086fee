"""`rv12l play`: publish a bag's messages over DDS with their timing (a small `ros2 bag play`)."""

from __future__ import annotations

import argparse
import math

from rv12l_dynamics.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'play', help="publish a bag's messages with their recorded timing (like ros2 bag play)",
        description="Publish a ROS 2 bag's messages over DDS at their recorded times, as an "
                    'external trajectory publisher would; the stand-in for `ros2 bag play`, which '
                    'is not installable from PyPI. Uses ROS_DOMAIN_ID and '
                    'ROS_AUTOMATIC_DISCOVERY_RANGE from the environment.')
    p.add_argument('bag', help='bag directory (sqlite3 or MCAP)')
    p.add_argument('--rate', type=float, default=1.0, help='speed factor (default: %(default)s)')
    p.add_argument('--clock', type=float, default=0.0, metavar='HZ',
                   help='also publish /clock at HZ (bag time, at most 10000), for nodes with use_sim_time '
                        '(default: 0, no clock)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='rename topics')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.engine.params import MAX_RATE_HZ

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise InputError(f'--rate must be a finite speed factor > 0, got {args.rate}')
    # Above 1 GHz the tick period rounds to 0 ns (one stamp published for ever); a negative or
    # NaN rate is no "no clock" a user meant: a use_sim_time node would wait for ever.
    if not (args.clock == 0.0 or (math.isfinite(args.clock) and 0.0 < args.clock <= MAX_RATE_HZ)):
        raise InputError(f'--clock must be 0 (no /clock) or a rate of Hz above 0 and at most {MAX_RATE_HZ:g}, '
                         f'got {args.clock}')
    remap = {}
    for item in args.remap:
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise InputError(f'--remap takes FROM:=TO, got {item!r}')
        remap[src] = dst
    import rclpy
    from rclpy.node import Node

    from rv12l_dynamics.ros.playback import play

    # Not sys.argv: rcl would read --remap FROM:=TO as a (deprecated) remap rule of its own.
    rclpy.init(args=[])
    node = Node('rv12l_play')
    try:
        stats = play(node, args.bag, rate=args.rate, clock_hz=args.clock, topics=args.topics, remap=remap)
        print(f'played {stats.messages} messages, {stats.bag_duration_s:.3f} s of bag in {stats.wall_s:.3f} s')
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
