#!/usr/bin/env python3
"""The demo a newcomer runs first (`make demo`): the paper's seam through torque_node over DDS.

1. The advisor plans the paper's example 3.3.2 seam from every inverse-kinematics branch of
   its start pose and recommends one.
2. For each of the paper's two initial configurations, torque_node is started as its own
   process (use_sim_time), the shipped bag of that seam is played into it over DDS as an
   external trajectory publisher would (with /clock, like `ros2 bag play --clock 500`), and
   everything the node publishes is recorded into a bag.
3. A seam report (the paper's figures 4-7: joint positions and drive torques over time, jump
   events marked, the torque breakdown, a table of events) is written for each recording.

On a ROS machine the same run is:
    ros2 run rv12l_dynamics torque_node --ros-args --params-file config/rv12l.yaml -p use_sim_time:=true
    ros2 bag record -o recorded effort_controller/commands torque_node/feedforward torque_node/torque_terms /diagnostics joint_states
    ros2 bag play bags/paper_seam_jump --clock 500

Output: demo_output/ (one folder per seam, with recorded/, torque_node.log and report/report.html).
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

# DDS never leaves this machine, for this process and the node it starts.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'ROS_DOMAIN_ID' not in os.environ:
    from rv12l_dynamics.ros.domains import claim_domain

    # A free domain, held while the demo runs: a test in the same one took a demo's or a
    # benchmark's torque_node for its own.
    _DOMAIN, _DOMAIN_LOCK = claim_domain()
    os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN)

PAPER_SMOOTH_Q0_DEG = (49.977, 67.675, 70.594, 94.864, 71.475, 32.93)
SEAMS = {
    'paper_seam_jump': 'initial configuration (-130.02, -2.95, 70.594, 72.93, -81.23, -68.48) deg',
    'paper_seam_smooth': 'initial configuration (49.977, 67.675, 70.594, 94.864, 71.475, 32.93) deg',
}
OUTPUTS = {
    'effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    'torque_node/feedforward': 'sensor_msgs/msg/JointState',
    'torque_node/torque_terms': 'std_msgs/msg/Float64MultiArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'joint_states': 'sensor_msgs/msg/JointState',
    'joint_trajectory': 'trajectory_msgs/msg/JointTrajectory',
}
CONTROL_RATE_HZ = 500.0
NODE_START_TIMEOUT_S = 60.0
"""How long (s) the demo waits for torque_node to command and subscribe (at load 12 it took up
to 10 s; the bag is not played into a node that is not there)."""


from rv12l_dynamics.bags.outputs import OutputError  # noqa: E402


def advise() -> None:
    from rv12l_dynamics.planning.advisor import advise_seam
    from rv12l_dynamics.robot.model import RobotModel

    print('== 1. which initial configuration avoids the jump (rv12l plan --advise) ==')
    advice = advise_seam(RobotModel.default(), (0.5, 0.4, 1.7), (30, 50, 60), (0.3, -0.7, 1.9), (20, -30, 50),
                         5.0, 0.01)
    ok = [b for b in advice.branches if b.ok]
    print(f'{len(ok)} of {len(advice.branches)} start configurations weld the seam without a jump')
    if advice.recommended is not None:
        best = advice.branches[advice.recommended]
        q0_deg = ', '.join(f'{math.degrees(v):.3f}' for v in best.q0_rad)
        print(f'recommended: {best.branch}, q0 = ({q0_deg}) deg')
    else:
        print(f'no start recommended: {advice.reason}')
    # The bags played next are the paper's two starts, not the recommendation: say where the
    # smooth one stands in the ranking (a viewer saw one start recommended and another played).
    paper = np.radians(PAPER_SMOOTH_Q0_DEG)
    smooth = min(advice.branches, key=lambda b: float(np.max(np.abs(np.asarray(b.q0_rad) - paper))))
    print(f"the demo plays the paper's two starts; its smooth one is {smooth.branch}, "
          + ('also without a jump' if smooth.ok else 'with a jump in this model'))


def node_executable() -> str:
    exe = Path(sys.prefix) / 'bin' / 'torque_node'
    return str(exe) if exe.is_file() else 'torque_node'


def run_seam(name: str, what: str, out_dir: Path) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from rv12l_dynamics.ros.playback import PlaybackError, Recorder, play, wait_for_peers

    bag = REPO / 'bags' / name
    if not bag.exists():
        raise SystemExit(f'demo: the shipped bag {bag} is missing (make it with scripts/make_bags.py)')
    print(f'\n== {name}: {what} ==')
    log = open(out_dir / 'torque_node.log', 'w')
    node_proc = subprocess.Popen(
        [node_executable(), '--ros-args', '--params-file', str(REPO / 'config' / 'rv12l.yaml'),
         '-p', 'use_sim_time:=true', '-p', f'control_rate_hz:={CONTROL_RATE_HZ}'],
        stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    peer = Node('demo_player', parameter_overrides=[Parameter('use_sim_time', value=True)])
    recorder = Recorder(peer, OUTPUTS)
    executor = SingleThreadedExecutor()
    executor.add_node(peer)
    running = True

    def spin() -> None:
        while running:
            executor.spin_once(timeout_sec=0.02)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        # Wait until torque_node commands and subscribes, as a player waits for its subscribers.
        # (Not a count of subscribers: the recorder's own joint_trajectory subscription is one.
        # joint_trajectory may be taken by the node's receiver process, discovered on its own.)
        try:
            wait_for_peers(peer, subscribed=['joint_trajectory'], published=['effort_controller/commands'],
                           timeout_s=NODE_START_TIMEOUT_S)
        except PlaybackError as err:
            raise SystemExit(f'demo: torque_node is not up ({err}); see {out_dir / "torque_node.log"}') from None
        if node_proc.poll() is not None:
            raise SystemExit(f'demo: torque_node exited; see {out_dir / "torque_node.log"}')
        stats = play(peer, bag, clock_hz=CONTROL_RATE_HZ)
        time.sleep(0.5)
        print(f'played {stats.messages} messages ({stats.bag_duration_s:.2f} s of bag) in {stats.wall_s:.2f} s')
    finally:
        running = False
        thread.join(timeout=2)
        node_proc.send_signal(signal.SIGINT)
        node_proc.wait(timeout=10)
        log.close()
    recorded = recorder.write(out_dir / 'recorded')
    executor.shutdown()
    peer.destroy_node()
    rclpy.try_shutdown()
    counts = {topic: recorder.count(topic) for topic in OUTPUTS}
    print(f'recorded {counts["effort_controller/commands"]} effort commands, '
          f'{counts["/diagnostics"]} diagnostic arrays -> {recorded}')
    return {'recorded': recorded, 'counts': counts}


def jump_warnings(recorded: Path) -> list[str]:
    """The jump warnings torque_node published, as lines for people."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    lines, seen = [], set()
    with AnyReader([recorded], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _, raw in reader.messages(connections=conns):
            for status in reader.deserialize(raw, conn.msgtype).status:
                values = {kv.key: kv.value for kv in status.values}
                if status.level >= 2 and status.name.endswith('input validation') and \
                        'trajectory rejected' in status.message:
                    # Refused when it came, before it moved: what the operator reads first.
                    key = ('refused', status.message)
                    if key not in seen:
                        seen.add(key)
                        lines.append(f'ERROR {status.name}: {status.message}')
                if status.level >= 1 and 'event.kind' in values and status.name.endswith('continuity'):
                    key = (values['event.kind'], values['event.joint'], values['event.t_s'])
                    if key not in seen:
                        seen.add(key)
                        # The status says when (from the trajectory's start) and what to do.
                        lines.append(f'{"WARN" if status.level == 1 else "ERROR"} {status.name}: '
                                     f'{status.message}')
    return lines


def report(recorded: Path, out_dir: Path, title: str) -> Path:
    """The seam report of what the live node published (report.py draws it as a replay)."""
    from rv12l_dynamics.bags.recording import summary_from_recording
    from rv12l_dynamics.report import write_report

    return write_report(summary_from_recording(recorded), out_dir, title=title)['html']


DEMO_MARKER = '.rv12l_demo'
"""The file that marks a folder the demo wrote, the only kind of folder it replaces."""


def claim_demo_folder(out: Path) -> None:
    """Make `out` an empty demo folder: replaced only if the demo wrote it (its marker), else
    refused; a user's folder given by mistake is never deleted."""
    from rv12l_dynamics.bags.outputs import Kind, claim

    def foreign(path: Path) -> str | None:
        return None if (path / DEMO_MARKER).is_file() else f'not a folder the demo wrote (no {DEMO_MARKER} in it)'

    claim(out, Kind('demo folder', foreign, without_force=True, empty_without_force=True))
    if out.exists():
        shutil.rmtree(out)
    out.mkdir()
    (out / DEMO_MARKER).write_text('written by rv12l_dynamics scripts/demo.py; replaced by its next run\n')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('-o', '--output', default=str(REPO / 'demo_output'), help='output folder (replaced)')
    args = parser.parse_args()
    out = Path(args.output)
    try:
        claim_demo_folder(out)
    except OutputError as err:
        print(f'demo: error: {err}', file=sys.stderr)
        return 2
    advise()
    results = {}
    for name, what in SEAMS.items():
        seam_dir = out / name
        seam_dir.mkdir()
        results[name] = run_seam(name, what, seam_dir)
        warnings = jump_warnings(results[name]['recorded'])
        results[name]['warnings'] = warnings
        print(f'jump warnings on /diagnostics: {len(warnings)}')
        for line in warnings[:8]:
            print('  ' + line)
        page = report(results[name]['recorded'], seam_dir / 'report', f'torque_node live: {name}')
        print(f'seam report: {page}')
    print('\n== outcome ==')
    for name, r in results.items():
        print(f'{name}: {len(r["warnings"])} jump warning(s)')
    print(f'open {out}/<seam>/report/report.html to see the seams (the paper\'s figures 4-7)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
