"""Offline bag replay: a recorded ROS 2 bag through TorquePipeline exactly as torque_node, into a new bag.

No rclpy here: bags are read and written with rosbags (sqlite3 and MCAP), messages are
turned into pipeline calls by the same functions of messages.py the live node uses, and
the control cycle runs on the bag's own clock: cycle k at t0 + k / control_rate_hz, where
t0 is the log time of the first input, after every input logged at or before that time.
The same bag and parameters give the same output bag, message for message, byte for byte.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
import math
import os
from pathlib import Path
import re
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.engine.encoder import OutputEncoder, diagnostic_array
from rv12l_dynamics.engine.messages import TORQUE_TERMS, stamp_s, trajectory_data, wrench_parts
from rv12l_dynamics.bags.outputs import (BAG, WriteFailed, claim, failure_text, is_write_failure, output_folder, staged,
                                         table_kind)
from rv12l_dynamics.bags.writer import BagWriter
from rv12l_dynamics.engine.trajectory import JointTrajectoryData

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator, Mapping, Sequence

    from rv12l_dynamics.engine.jumps import CheckedSample, JumpEvent
    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.engine.pipeline import ComputedSample, CycleResult, TorquePipeline

NODE_NAME = 'torque_node'

JOINT_STATE = 'sensor_msgs/msg/JointState'
TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
WRENCH = 'geometry_msgs/msg/WrenchStamped'
FLOAT_ARRAY = 'std_msgs/msg/Float64MultiArray'
DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'

INPUTS: dict[str, str] = {'joint_states': JOINT_STATE, 'joint_trajectory': TRAJECTORY, 'tool_wrench': WRENCH}
"""torque_node's subscriptions: name as the node writes it -> message type."""

OUTPUTS: dict[str, str] = {'effort_controller/commands': FLOAT_ARRAY, '~/feedforward': JOINT_STATE,
                           '~/torque_terms': FLOAT_ARRAY, '/diagnostics': DIAGNOSTICS}
"""torque_node's publishers: name as the node writes it -> message type."""

DEFAULT_STORAGE = 'mcap'
"""The output bag's storage unless one is asked for: MCAP, ros2 bag's default since Iron (so
Jazzy's), and the faster to write here (an sqlite3 row costs ~2 us to insert, more than the
rest of a replayed cycle; see docs/performance.md)."""
OUTPUT_SUFFIX = '_replay'
EXIT_NO_COMMANDS = 4
"""Exit status of a replay (or report) that produced no effort command: nothing to judge the
seam by (the reason is one warning line)."""
PLAN_KEY = 'rv12l_dynamics.plan'
"""A bag's metadata custom_data key holding `rv12l plan -o`'s account of the seam (JSON:
start configuration, branch, verdict, the advisor's recommendation), carried into its replay."""
SUMMARY_KEY = 'rv12l_dynamics.summary'
"""The output bag's metadata custom_data key holding the replay's own account (JSON, see
summary_record): what a report of the output bag draws it with, so both agree."""
"""A bag's replay goes beside it as <bag>_replay unless an output path is given."""


class ReplayError(Rv12lError):
    """A bag that cannot be replayed: missing, unreadable, without the needed topics, of
    unexpected message types, a bad parameters file, or an output path that is taken."""


# -- names --------------------------------------------------------------------------------

def _normalize_namespace(namespace: str) -> str:
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    if ns and not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', ns):
        raise ReplayError(f'namespace {namespace!r} is not a valid ROS namespace')
    return ns


def resolve_name(name: str, namespace: str = '', node: str = NODE_NAME) -> str:
    """A topic name as written in the node, fully qualified as rcl expands it:
    '~/x' -> '<ns>/<node>/x', 'x' -> '<ns>/x', '/x' stays."""
    ns = _normalize_namespace(namespace)
    if name.startswith('~'):
        return f'{ns}/{node}{name[1:]}'
    if name.startswith('/'):
        return name
    return f'{ns}/{name}'


class TopicMap:
    """Where each of the node's topics is, after its namespace and remapping rules.

    Rules are 'from:=to' as on a `--ros-args -r` command line; both sides are expanded in
    the node's namespace before matching, as rcl does, so 'joint_states:=/cell1/joint_states'
    and '/joint_states:=/cell1/joint_states' mean the same.
    """

    def __init__(self, namespace: str = '', remaps: Sequence[str] | Mapping[str, str] = ()) -> None:
        self.namespace = _normalize_namespace(namespace)
        pairs = remaps.items() if hasattr(remaps, 'items') else [parse_remap(r) for r in remaps]
        rules = {resolve_name(a, self.namespace): resolve_name(b, self.namespace) for a, b in pairs}
        self.names: dict[str, str] = {}
        for name in (*INPUTS, *OUTPUTS):
            full = resolve_name(name, self.namespace)
            self.names[name] = rules.pop(full, full)
        if rules:
            known = ', '.join(resolve_name(n, self.namespace) for n in (*INPUTS, *OUTPUTS))
            raise ReplayError(f'remapping rule(s) for {", ".join(rules)} match none of the node\'s '
                              f'topics ({known})')

    def __getitem__(self, name: str) -> str:
        return self.names[name]


def parse_remap(rule: str) -> tuple[str, str]:
    """'from:=to' -> (from, to)."""
    if ':=' not in rule:
        raise ReplayError(f'topic remapping {rule!r} must read FROM:=TO, e.g. joint_states:=/cell1/joint_states')
    a, b = (s.strip() for s in rule.split(':=', 1))
    if not a or not b:
        raise ReplayError(f'topic remapping {rule!r} has an empty side')
    return a, b


# -- parameters ---------------------------------------------------------------------------

def load_params_file(path: str | Path, namespace: str = '', node: str = NODE_NAME) -> dict[str, Any]:
    """The parameter values a ROS 2 params YAML gives the node `<namespace>/<node>`, by rcl's
    rules (rv12l_dynamics.engine.params_file); a file with no section for it is refused with the
    sections it has."""
    from rv12l_dynamics.engine import params_file

    fqn = f'{_normalize_namespace(namespace)}/{node}'
    try:
        values, reason = params_file.values_for(path, fqn)
    except params_file.ParamsFileError as err:
        raise ReplayError(str(err)) from None
    if reason:
        raise ReplayError(reason)
    return values


@dataclass
class NodeSetup:
    """What torque_node builds from its parameters, built the same way without ROS."""

    values: dict[str, Any]
    robot: RobotModel
    joints: tuple[str, ...]
    ignored: list[str]

    @classmethod
    def from_values(cls, given: Mapping[str, Any]) -> NodeSetup:
        """Validate `given` against the parameter table (defaults for the rest), build the robot."""
        from rv12l_dynamics.errors import InputError
        from rv12l_dynamics.engine.node_config import (
            command_joints, default_values, full_parameter_table, robot_from_params, undeclared_parameters)
        from rv12l_dynamics.engine.params import NODE_PARAMETERS

        base = {p.name: p for p in NODE_PARAMETERS}
        values = {name: spec.validate(given[name]) if name in given else spec.default
                  for name, spec in base.items()}
        robot = robot_from_params(values)
        table = full_parameter_table(robot)
        values = default_values(table)
        for name, value in given.items():
            if name in table:
                values[name] = table[name].validate(value)
        # As rclpy, a params file may set parameters the node never declares: they are ignored.
        try:
            ignored = undeclared_parameters(given, table, robot)
        except InputError as err:
            raise ReplayError(str(err)) from None
        return cls(values, robot, command_joints(values, robot), ignored)

    def pipeline(self) -> TorquePipeline:
        from rv12l_dynamics.engine.node_config import config_from_params, thresholds_from_params
        from rv12l_dynamics.engine.pipeline import TorquePipeline

        return TorquePipeline(self.robot, config_from_params(self.values, self.robot),
                              thresholds_from_params(self.values, self.robot))


def parse_param(text: str) -> tuple[str, Any]:
    """'name:=value' (value in YAML, as `ros2 run ... -p`, its numbers typed as rcl does) -> (name, value)."""
    import yaml

    from rv12l_dynamics.engine.params_file import load_values
    from rv12l_dynamics.textfile import DuplicateKeyError, yaml_error_line

    if ':=' not in text:
        raise ReplayError(f'parameter {text!r} must read NAME:=VALUE, e.g. control_rate_hz:=1000.0')
    name, raw = text.split(':=', 1)
    try:
        return name.strip(), load_values(raw)
    except DuplicateKeyError as err:
        raise ReplayError(f'parameter {name}: value {raw!r}: {err}') from None
    except yaml.YAMLError as err:
        raise ReplayError(f'parameter {name}: value {raw!r} is not valid YAML: {yaml_error_line(err)}') from None


# -- options and results ------------------------------------------------------------------

@dataclass
class ReplayOptions:
    """How to replay.

    Attributes:
        params_file: The node's ROS 2 params YAML (None: the table defaults).
        parameters: NAME -> value overrides applied after the file (as `-p NAME:=VALUE`).
        namespace: The node's namespace ('' or '/cell1'); relative topic names expand in it.
        remaps: Topic remapping rules 'FROM:=TO'.
        with_inputs: Copy the input topics into the output bag too.
        force: Replace an existing output bag.
        storage: Output storage 'sqlite3' or 'mcap' (None: DEFAULT_STORAGE, MCAP, whatever the
            input bag's storage).
        progress: Progress bar on stderr (None: only when stderr is a TTY).
        record: Keep the per-cycle series (for reports) in the summary.
        columnar: Take the columnar fast path (rv12l_dynamics.bags.columnar) for the regular
            stretches of the bag; the output is the same, byte for byte. False: every
            message and cycle one at a time.
    """

    params_file: str | Path | None = None
    parameters: Mapping[str, Any] = field(default_factory=dict)
    namespace: str = ''
    remaps: Sequence[str] = ()
    with_inputs: bool = False
    force: bool = False
    storage: str | None = None
    progress: bool | None = None
    record: bool = False
    columnar: bool = True


@dataclass
class ReplaySeries:
    """The published cycles of a replay, columnar, command joint order.

    Attributes:
        joint_names: Column order of the per-joint arrays.
        t_s: Cycle times, s, on the bag clock; t0_s is the first input's log time (s).
        q_rad, qd_rad_s, qdd_rad_s2: State the torques were computed for.
        tau_nm: Commanded torques, N m (after clamping).
        terms_nm: Eq. 2 terms, N m, keyed as messages.TORQUE_TERMS (before clamping).
        source: Per cycle: 'trajectory', 'measured' or 'gravity_hold'.
        events: Every jump-detector event, in time order.
        effort_limit_nm: Per joint, the effort limit (N m) the torques were clamped to, when
            known (the report's axes are bounded by it).
        residual: When joint_states carried efforts: (stamp times s, residuals N m in model
            joint order, thresholds N m, model joint names, contacts) of the torque-residual
            supervision; None otherwise.
    """

    joint_names: tuple[str, ...]
    t0_s: float
    t_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    tau_nm: np.ndarray
    terms_nm: dict[str, np.ndarray]
    source: list[str]
    events: list[JumpEvent]
    effort_limit_nm: np.ndarray | None = None
    residual: tuple | None = None


@dataclass
class ReplaySummary:
    """What a replay did (see `format()` for the printed form).

    Attributes:
        bag, output: Input bag and the output bag written (None: none written).
        cycles: Control cycles run; commands: those that published an effort command.
        inputs: Messages delivered per input ('joint_states', ...).
        rejected: Inputs the pipeline rejected, per input.
        diagnostics: DiagnosticArray messages written.
        duration_s: Bag time covered by the cycles, s.
        wall_s: Wall time of the replay, s.
        events: Every jump-detector event; peak_torque_nm |tau| (N m) per joint and
            peak_time_s when, s after t0_s (the first input's log time, s).
        stale_cycles: Cycles with joint_states stale after the first one came (gravity hold
            or nothing commanded, and no jump detection), with the reason in warnings.
        damaged: Why reading stopped early (the output holds what was read), or that damaged
            chunks were skipped (see gaps), else None.
        gaps: bagread.ChunkGap of every damaged MCAP chunk skipped (the chunks after it were
            read): its log time range and the input messages lost.
        warnings: Anything else the user should know.
        nonfinite_torques: joint -> commanded torques that were inf or nan (a recording of
            the node; left out of the peaks).
        series: The per-cycle series when ReplayOptions.record.
        recording: Read from a recording of the node's outputs (recording.py), not replayed.
        start_branch: IK branch label of the first published cycle's configuration (when
            the series is kept and the command joints are the arm's), e.g. 'front/down/noflip'.
        columnar: What the columnar fast path did (cycles and messages it and the general
            code took, blocks, 'seconds' per part), or None when it was not used.
    """

    bag: Path
    output: Path | None
    joint_names: tuple[str, ...]
    cycles: int = 0
    commands: int = 0
    inputs: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)
    diagnostics: int = 0
    duration_s: float = 0.0
    wall_s: float = 0.0
    events: list = field(default_factory=list)
    peak_torque_nm: dict[str, float] = field(default_factory=dict)
    peak_time_s: dict[str, float] = field(default_factory=dict)
    clamped_cycles: int = 0
    contacts: list = field(default_factory=list)
    """residual.Contact of every contact the torque-residual supervision raised (joint_states
    with efforts), in time order."""
    stale_cycles: int = 0
    t0_s: float = 0.0
    damaged: str | None = None
    gaps: list = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    nonfinite_torques: dict[str, int] = field(default_factory=dict)
    series: ReplaySeries | None = None
    columnar: dict[str, Any] | None = None
    recording: bool = False
    messages_read: int = 0
    """Messages a recording's reader went through (all topics read); 0 for a replay."""
    start_branch: str | None = None

    @property
    def jumps_by_kind(self) -> Counter:
        return Counter(e.kind.value for e in self.events)

    @property
    def speed_x(self) -> float:
        """Bag time replayed per wall second (x real time)."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def exit_status(self) -> int:
        """0: clean; 1: the bag was damaged, messages were skipped, or commanded torques were
        not finite (output written anyway); EXIT_NO_COMMANDS (4): no effort command at all."""
        if self.commands == 0:
            return EXIT_NO_COMMANDS
        return 1 if self.damaged or self.nonfinite_torques or any('skipped' in w for w in self.warnings) else 0

    def format(self) -> str:
        lines = [f'read {self.bag}: a recording of torque_node\'s outputs (drawn as recorded, not replayed)'
                 if self.recording else
                 f'replayed {self.bag}' + (f' -> {self.output}' if self.output else ' (no output bag)')]
        ins = ', '.join(f'{n} {self.inputs[n]}' for n in INPUTS if self.inputs[n]) or 'none'
        lines.append(f'  inputs: {ins}' + (
            '; rejected: ' + ', '.join(f'{k} {v}' for k, v in sorted(self.rejected.items()))
            if self.rejected else ''))
        lines.append(f'  samples: {self.cycles} cycles, {self.commands} effort commands, '
                     f'{self.diagnostics} diagnostic arrays; {self.clamped_cycles} cycles beyond effort limits'
                     + (f'; {self.stale_cycles} with joint_states stale (not checked for jumps)'
                        if self.stale_cycles else ''))
        if self.recording:  # only read, not replayed: a speed against real time would mean nothing
            lines.append(f'  duration: {self.duration_s:.3f} s of bag time; read {self.messages_read} messages '
                         f'in {self.wall_s:.2f} s')
        else:
            lines.append(f'  duration: {self.duration_s:.3f} s of bag time in {self.wall_s:.2f} s '
                         f'({self.speed_x:.1f}x real time, {self.cycles / self.wall_s if self.wall_s else 0:.0f} '
                         'cycles/s)')
        if self.contacts:
            lines.append(f'  contacts (torque residual): {len(self.contacts)}, the first at '
                         f't0+{self.contacts[0].detected_s - self.t0_s:.3f} s on {", ".join(self.contacts[0].joints)}')
        kinds = self.jumps_by_kind
        lines.append('  jumps: ' + (', '.join(f'{k} {v}' for k, v in sorted(kinds.items())) if kinds else 'none'))
        # As the node's /diagnostics and log show them: one line per incident, with the remedy.
        for inc in diagnostics.incidents(self.events):
            p = inc.primary
            lines.append(f'  {diagnostics.LEVEL_NAMES[inc.severity]} {inc.check}: {p.kind.value}'
                         + (f' ({", ".join(p.joints)})' if p.joints else '') + f' [{inc.findings()}]: '
                         + diagnostics.incident_message(inc))
        if self.peak_torque_nm:
            lines.append('  peak |torque|, N m: ' + ', '.join(
                f'{j} {self.peak_torque_nm[j]:.1f} (t0+{self.peak_time_s[j]:.3f} s)'
                + (f' NON-FINITE x{self.nonfinite_torques[j]}' if j in self.nonfinite_torques else '')
                for j in self.joint_names))
        for w in self.warnings:
            lines.append(f'  warning: {w}')
        t0_ns = round(self.t0_s * 1e9) if self.cycles else None
        for gap in self.gaps:
            lines.append(f'  GAP: {gap.describe(t0_ns)}')
        if self.damaged:
            lines.append(f'  DAMAGED BAG: {self.damaged}; the output holds '
                         + ('everything else' if self.damaged == self.gaps_text()
                            else 'what could be read' if self.gaps else 'what was read before'))
        return '\n'.join(lines)

    def gaps_text(self) -> str | None:
        """The damaged chunks (MCAP) or pages (sqlite3) skipped, in one phrase (None: none)."""
        if not self.gaps:
            return None
        n = len(self.gaps)
        pages = sum(g.rows is not None for g in self.gaps)
        rows = sum(g.rows[1] - g.rows[0] + 1 for g in self.gaps if g.rows)
        unindexed = sum(g.lost is None and g.rows is None for g in self.gaps)
        lost = [f'{sum(g.lost_total or 0 for g in self.gaps)} input messages lost'] if pages < n else []
        if rows:
            lost.append(f'{rows} rows of unknown topics lost')
        if unindexed:
            lost.append(f'what {unindexed} chunk{"s" if unindexed > 1 else ""} without an index held lost')
        what = ('page' if pages == n else 'chunk' if not pages else 'chunk or page') + ('s' if n > 1 else '')
        return (f'{n} damaged {what} skipped ({", ".join(lost)}): log time '
                + ', '.join(f'{g.start_ns * 1e-9:.3f}-{g.end_ns * 1e-9:.3f} s' for g in self.gaps))

    def row(self) -> dict[str, Any]:
        """One line of the folder summary table."""
        out: dict[str, Any] = {'bag': self.bag.name, 'output': str(self.output or ''), 'cycles': self.cycles,
                               'duration_s': f'{self.duration_s:.3f}', 'jumps': len(self.events)}
        for kind, n in sorted(self.jumps_by_kind.items()):
            out[f'jumps.{kind}'] = n
        for j in self.joint_names:
            out[f'peak_nm.{j}'] = f'{self.peak_torque_nm.get(j, 0.0):.3f}'
        out['speed_x'] = f'{self.speed_x:.1f}'
        out['damaged'] = self.damaged or ''
        return out


# -- reading ------------------------------------------------------------------------------

def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


CDR_SLACK = 32
"""Bytes after the end of a message's CDR content that deserialize_cdr lets pass, plus half
the content's length."""


def deserialize_cdr(ts: Any, raw: bytes | memoryview, typename: str) -> Any:
    """rosbags' typestore.deserialize_cdr, also for the messages rclpy itself reads.

    A message published from rclpy.serialization.serialize_message() carries Fast-CDR's slack
    at its end: its buffer is sized for the worst-case alignment of every array (8 bytes for a
    JointState with no efforts, 8 more per JointTrajectory point: 800 for 100 points, seen).
    rclpy's subscribers and torque_node read such messages; rosbags refuses anything past 3
    bytes ("size mismatch"), so a bag of them would replay as nothing. More than CDR_SLACK
    bytes plus half the content is still refused: not a message of that type.
    """
    from rosbags.serde import SerdeError

    try:
        return ts.deserialize_cdr(raw, typename)
    except SerdeError as err:
        if 'size mismatch' not in str(err):
            raise
        msgdef = ts.get_msgdef(typename)
        func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
        message, pos = func(raw[4:], 0, msgdef.cls, ts)
        if len(raw) - 4 - pos > CDR_SLACK + pos // 2:
            raise
        return message


@dataclass
class _Stream:
    """The needed messages of a bag in log-time order, and what went wrong reading them."""

    topics: dict[str, str]  # bag topic -> input name ('joint_states', ...)
    start_ns: int
    end_ns: int
    expected: int
    messages: Iterator[tuple[str, int, bytes]]
    deserialize: Callable[[bytes, str], Any]
    damaged: str | None = None
    gaps: list = field(default_factory=list)  # bagread.ChunkGap: damaged chunks skipped, filled as read
    notes: list[str] = field(default_factory=list)  # what the summary should say about the selection


def split_by_type(available: Sequence[tuple[str, str]],
                  expected: Mapping[str, str]) -> tuple[set[str], dict[str, list[str]], list[str]]:
    """Of the (topic, type) pairs `available`, on the topics of `expected` (topic -> type):
    the topics that carry their expected type, topic -> the other types each carries, and a
    note for each topic that carries both (only its connections of the expected type are to
    be read: another publisher's messages on the same name are not these)."""
    right: set[str] = set()
    others: dict[str, list[str]] = {}
    for topic, msgtype in available:
        if topic not in expected:
            continue
        if msgtype == expected[topic]:
            right.add(topic)
        elif msgtype not in others.setdefault(topic, []):
            others[topic].append(msgtype)
    notes = [f'topic {topic} also carries {", ".join(types)}: not read, only its {expected[topic]} messages are'
             for topic, types in others.items() if topic in right]
    return right, others, notes


def _select(bag: Path, topics: TopicMap,
            available: Sequence[tuple[str, str]]) -> tuple[dict[str, str], list[str]]:
    """bag topic -> input name for the node's inputs among `available` (topic, type) pairs,
    and a note for each input topic that also carries other types (split_by_type). A topic
    with none of the input's type is an error: the bag was recorded with other names (--topic)."""
    wanted = {topics[name]: name for name in INPUTS}
    right, others, notes = split_by_type(available, {topic: INPUTS[name] for topic, name in wanted.items()})
    for topic, types in others.items():
        name = wanted[topic]
        if topic not in right:
            raise ReplayError(f'bag {bag}: topic {topic} carries {", ".join(types)}, but torque_node\'s '
                              f'{name} input is {INPUTS[name]}')
    chosen = {topic: wanted[topic] for topic in right}
    unused = _unused_inputs(topics, available, chosen)
    if not set(chosen.values()) & {'joint_states', 'joint_trajectory'}:
        have = ', '.join(f'{t} ({m})' for t, m in available) or 'no topics'
        raise ReplayError(f'bag {bag} has none of the topics torque_node needs ('
                          f'{topics["joint_states"]} or {topics["joint_trajectory"]}); it has {have}. '
                          'Use --namespace or --topic NAME:=TOPIC if it was recorded under other names'
                          + ''.join(f'; {u}' for u in unused))
    return chosen, notes + unused


def _unused_inputs(topics: TopicMap, available: Sequence[tuple[str, str]], chosen: Mapping[str, str]) -> list[str]:
    """One line per input the node does not get although the bag has a topic of its type
    elsewhere (another namespace or name): the topic, and the --topic rule that would use it.
    The node's own output topics (a replay's output bag) are not offered."""
    own = {topics[name] for name in OUTPUTS}
    lines = []
    for name, msgtype in INPUTS.items():
        if name in chosen.values():
            continue
        others = sorted({t for t, m in available if m == msgtype and t not in chosen and t not in own})
        if others:
            lines.append(f'topic{"s" if len(others) > 1 else ""} {", ".join(others)} of type {msgtype} '
                         f'present but unused: torque_node\'s {name} input is {topics[name]}; to use '
                         f'{"one" if len(others) > 1 else "it"}: --topic {name}:={others[0]}')
    return lines


def _open_bag(bag: Path, topics: TopicMap, reader_box: list, ts, bulk: bool = False) -> _Stream:
    """Open `bag` and select the node's input topics (typed errors for everything wrong);
    a bag rosbags cannot open is salvaged (bagsalvage) up to its damage. With `bulk`, the
    messages come from rv12l_dynamics.bags.bagread where it can read the storage (the same
    messages, order and errors as rosbags', with fewer calls per message)."""
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise ReplayError(f'bag not found: {bag}')
    if not bag.is_dir() or not (bag / 'metadata.yaml').is_file():
        raise ReplayError(f'{bag} is not a ROS 2 bag: a bag is a folder with a metadata.yaml')
    reader = AnyReader([bag], default_typestore=ts)
    try:
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a broken bag
        return _salvaged(bag, topics, ts, err)
    reader_box.append(reader)
    chosen, notes = _select(bag, topics, [(c.topic, c.msgtype) for c in reader.connections])
    conns = [c for c in reader.connections if c.topic in chosen and c.msgtype == INPUTS[chosen[c.topic]]]

    from rv12l_dynamics.bags.bagread import bulk_messages, skipping_messages

    gaps: list = []
    messages = bulk_messages(reader, conns, gaps) if bulk else None
    return _Stream(chosen, reader.start_time, reader.end_time, sum(c.msgcount for c in conns),
                   skipping_messages(reader, conns, gaps) if messages is None else messages,
                   lambda raw, typ: deserialize_cdr(reader.typestore, raw, typ), gaps=gaps, notes=notes)


def _salvaged(bag: Path, topics: TopicMap, ts, cause: Exception) -> _Stream:
    from rv12l_dynamics.bags.bagsalvage import SalvageError, salvage

    try:
        got = salvage(bag, wanted={topics[name]: INPUTS[name] for name in INPUTS})
    except SalvageError as err:
        raise ReplayError(f'bag {bag} cannot be opened ({cause or type(cause).__name__}) nor salvaged '
                          f'({err})') from cause
    if not got.messages:
        raise ReplayError(f'bag {bag} cannot be opened ({cause or type(cause).__name__}) and no input '
                          f'message could be salvaged from it ({got.error or "no messages"})') from cause
    chosen, notes = _select(bag, topics, sorted(got.topics))
    msgs = [m for m in got.messages if m[0] in chosen]
    start = msgs[0][1] if msgs else 0
    end = msgs[-1][1] if msgs else 0
    stream = _Stream(chosen, start, end, len(msgs), iter(msgs), lambda raw, typ: deserialize_cdr(ts, raw, typ),
                     notes=notes, gaps=list(got.gaps))
    stream.damaged = (f'the storage file is damaged ({cause}); salvaged {len(msgs)} input messages '
                      f'up to log time {end * 1e-9:.6f} s by reading it front to back'
                      + (f' ({got.error})' if got.error else ''))
    return stream


# -- the replay ---------------------------------------------------------------------------

class _Progress:
    """A one-line progress bar on stderr, redrawn at most every 0.1 s of wall time."""

    def __init__(self, enabled: bool, start_ns: int, end_ns: int, label: str) -> None:
        self.enabled = enabled
        self.start_ns, self.span = start_ns, max(end_ns - start_ns, 1)
        self.label = label
        self.next_draw = 0.0

    def update(self, t_ns: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self.next_draw and not force:
            return
        self.next_draw = now + 0.1
        frac = min(max((t_ns - self.start_ns) / self.span, 0.0), 1.0)
        bar = '#' * int(30 * frac)
        sys.stderr.write(f'\r{self.label} [{bar:<30}] {100 * frac:5.1f}% '
                         f'{(t_ns - self.start_ns) * 1e-9:8.2f}/{self.span * 1e-9:.2f} s')
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write('\n')
            sys.stderr.flush()


class Replayer:
    """Drives one TorquePipeline over a bag's messages as torque_node's callbacks would.

    Use `replay_bag()`; this class is the loop, kept apart so that it can be fed messages
    from any source (`feed(input name, log time ns, message)` then `run_until(t ns)`).
    """

    def __init__(self, setup: NodeSetup, topics: TopicMap, ts, out: BagWriter | None, summary: ReplaySummary,
                 record: bool) -> None:
        self.setup = setup
        self.values = setup.values
        self.pipeline = setup.pipeline()
        self.joints = setup.joints
        self.idx = np.array([setup.robot.joint_names.index(j) for j in self.joints])
        from rv12l_dynamics.engine.pipeline import DiagnosticsSchedule, StateSchedule

        self.schedule = DiagnosticsSchedule(self.values['diagnostics.period_s'])
        self.state_rate_hz = float(self.values.get('state_publish_rate_hz', 0.0))
        self.state_schedule = StateSchedule(self.state_rate_hz)
        self.hardware_id = self.values['diagnostics.hardware_id']
        self.rate_hz = float(self.values['control_rate_hz'])
        self.period_ns = 1e9 / self.rate_hz
        # Parameter added with torque_node's joint_states-triggered cycle; 'timer' before it.
        self.triggered = self.values.get('cycle_trigger', 'timer') == 'joint_states'
        self.topics = topics
        self.out = out
        self.encoder = OutputEncoder(self.joints)
        self.ts = ts
        self.summary = summary
        self.t0_ns: int | None = None
        self.k = 0  # next timer cycle
        self.last_cycle_ns: int | None = None
        n = len(self.joints)
        self.terms_buf = np.zeros((len(TORQUE_TERMS), n))
        self.peak = np.zeros(n)
        self.peak_t = np.zeros(n)
        self.record = record
        self.rows: dict[str, list] = {k: [] for k in ('t', 'q', 'qd', 'qdd', 'tau', 'terms', 'source')}
        self.topic_ns = {name: topics[name] for name in OUTPUTS}
        from rv12l_dynamics.engine.node_config import contact_from_params

        # The torque-residual supervision, as the node runs it on joint_states' efforts.
        self.contact = contact_from_params(self.values, self.pipeline.robot)
        self._contact_idx: tuple[tuple[str, ...], np.ndarray] | None = None
        self.residual_rows: list[tuple[float, np.ndarray]] = []

    # -- the clock --

    def cycle_ns(self, k: int) -> int:
        """Time of timer cycle k, ns: t0 + k / rate, rounded to the ns (a ROS time)."""
        return self.t0_ns + round(k * self.period_ns)

    def run_until(self, t_ns: int) -> None:
        """Run every timer cycle strictly before t_ns (inputs at t_ns come first)."""
        if self.t0_ns is None:
            self.t0_ns = t_ns
        while self.cycle_ns(self.k) < t_ns:
            self._timer(self.cycle_ns(self.k))
            self.k += 1

    def finish(self, last_ns: int) -> None:
        """Cycles up to and including the first one at or after the last input."""
        if self.t0_ns is None:
            return
        while self.k == 0 or self.cycle_ns(self.k - 1) < last_ns:
            self._timer(self.cycle_ns(self.k))
            self.k += 1
        if self.contact is not None:
            from rv12l_dynamics.engine.residual import contact_message

            # Said with their final account (the wrench at each contact's peak), the first five.
            for contact in self.summary.contacts[:5]:
                self.summary.warnings.append(
                    f'contact: {contact_message(contact, self.pipeline.robot.joint_names, self.t0_ns * 1e-9)}')

    def _timer(self, t_ns: int) -> None:
        if self.triggered:
            # torque_node's hold timer: cycles at the control rate only while joint_states are
            # stale (older than joint_state_timeout_s). The node's 100 Hz watchdog starts that
            # timer up to 10 ms after they go stale; here the first hold cycle is the first
            # control-rate instant after, the node's own phase being unknown to a bag.
            if self.pipeline.joint_state_stale(t_ns * 1e-9):
                self.cycle(t_ns)
        else:
            self.cycle(t_ns)

    # -- inputs, as torque_node's callbacks --

    def feed(self, name: str, t_ns: int, msg: Any) -> None:
        now = t_ns * 1e-9
        s = self.summary
        s.inputs[name] += 1
        if name == 'joint_states':
            others = self.pipeline.joint_states_not_the_arm
            reason = self.pipeline.joint_state(msg.name, msg.position, msg.velocity, stamp_s(msg.header.stamp), now)
            if (reason is None and self.contact is not None and self.pipeline.joint_states_not_the_arm == others
                    and len(msg.effort)):
                self._supervise_contact(msg)
            if others == 0 and self.pipeline.joint_states_not_the_arm == 1:
                s.warnings.append(f'joint_states at t={now:.6f} s name none of the arm\'s joints ({", ".join(msg.name)}): '
                                  'another device\'s, ignored (as the node does; counted in input validation)')
            if self.pipeline.late_start:
                s.warnings.append(f'at {self._since_t0(now)}: {self.pipeline.late_start}')
                self.pipeline.late_start = None
            refused = self.pipeline.refused_on_activation
            if refused:  # the trajectory that waited for this first state
                self.pipeline.refused_on_activation = None
                self._trajectory_refused(refused, t_ns)
            if self.triggered:
                self.cycle(t_ns)
        elif name == 'joint_trajectory':
            # (the columnar path hands over the trajectory already decoded)
            data = msg if isinstance(msg, JointTrajectoryData) else trajectory_data(msg)
            reason = self.pipeline.trajectory(data, now)
            if reason:
                self._trajectory_refused(reason, t_ns, count=False)
        else:
            frame_id, force, torque, stamp = wrench_parts(msg)
            reason = self.pipeline.tool_wrench(frame_id, force, torque, stamp, now)
        if reason:
            s.rejected[name] += 1
            if s.rejected[name] == 1:
                s.warnings.append(f'first rejected {name} at {self._since_t0(now)}: {reason}')

    def _supervise_contact(self, msg: Any) -> None:
        """The accepted state's efforts through the residual observer (ContactSupervisor), as
        torque_node's _supervise_contact; contacts counted in the summary and said as warnings."""
        p, c = self.pipeline, self.contact
        names = tuple(msg.name)
        if len(msg.effort) != len(names):
            c.update(np.array([p.state_stamp_s]), p.q_meas, p.qd_meas, None)
            return
        if self._contact_idx is None or self._contact_idx[0] != names:
            self._contact_idx = (names, p.robot.index_of(names))
        if c.t0_s is None:
            c.t0_s = self.t0_ns * 1e-9  # its status's times since the first input, as the summary's
        started = c.update(np.array([p.state_stamp_s]), p.q_meas, p.qd_meas,
                           np.asarray(msg.effort, dtype=float)[self._contact_idx[1]],
                           *p.wrench_of_state())  # the welding force is no contact
        if self.record and c.residual_nm is not None:
            self.residual_rows.append((p.state_stamp_s, c.residual_nm.copy()))
        contacts = self.summary.contacts
        contacts.extend(started)
        # The latest account of the last contact: its peak so far (the wrench that explains it), its end.
        latest = c.contact_state.active or c.last
        if contacts and latest is not None and latest.onset_s == contacts[-1].onset_s:
            contacts[-1] = latest

    def contact_status(self) -> diagnostics.Status:
        level, message, values = self.contact.status_fields(self.pipeline.state_stamp_s)
        return diagnostics.Status(level, f'{NODE_NAME}: contact', message, self.hardware_id, values)

    def _since_t0(self, now_s: float) -> str:
        """A bag time as the summary's other times are given: s after the first input."""
        if self.t0_ns is None:
            return f't={now_s:.6f} s'
        return f't0+{now_s - self.t0_ns * 1e-9:.3f} s'

    def _trajectory_refused(self, reason: str, t_ns: int, count: bool = True) -> None:
        """torque_node publishes a rejected trajectory's statuses at once."""
        now = t_ns * 1e-9
        statuses = self.pipeline.statuses(NODE_NAME, now, self.hardware_id)
        self._send([st for st in statuses if st.level != diagnostics.OK], t_ns)
        if count:
            s = self.summary
            s.rejected['joint_trajectory'] += 1
            if s.rejected['joint_trajectory'] == 1:
                s.warnings.append(f'first rejected joint_trajectory at {self._since_t0(now)}: {reason}')

    # -- the cycle, as torque_node._on_cycle --

    def cycle(self, t_ns: int, checked: CheckedSample | None = None, computed: ComputedSample | None = None) -> None:
        """The timer cycle at t_ns (ns); checked, computed: its sample as the fast path's
        evaluation checked it and its block computed it (TorquePipeline.cycle's)."""
        now = t_ns * 1e-9
        p = self.pipeline
        cause = p.stale_cause
        result = p.cycle(now, checked, computed)
        s = self.summary
        s.cycles += 1
        if p.stale and p.have_state and p.config.joint_state_timeout_s > 0 and p.stale_cause in ('stamps', 'arrival'):
            s.stale_cycles += 1
            # Said when it starts (the first five times): the cycles of a seam replayed on
            # gravity hold are not what the node would command on the robot.
            if p.stale_cause != cause and sum(1 for w in s.warnings if ': joint_states stale' in w) < 5:
                s.warnings.append(f'from {self._since_t0(now)}: {p.faults["freshness"].reason}')
        self.last_cycle_ns = t_ns
        if result.publish:
            s.commands += 1
            self._publish(result, t_ns)
        if result.events:
            s.events.extend(result.events)
        if result.clamped.any():
            s.clamped_cycles += 1
        due = self.schedule.due(self.pipeline, result, now, NODE_NAME, self.hardware_id)
        if due is not None:
            # The node adds the loop-timing status (wall clock) to the periodic set; a bag has
            # no wall clock to report, so replay leaves it out rather than invent one.
            statuses, periodic = due
            if periodic and self.contact is not None and self.contact.samples:
                statuses = [*statuses, self.contact_status()]
            self._send(statuses, t_ns)

    def _publish(self, result: CycleResult, t_ns: int) -> None:
        idx = self.idx
        tau = result.tau_nm[idx]
        terms = result.terms
        for row, name in enumerate(TORQUE_TERMS):
            self.terms_buf[row] = getattr(terms, name)[idx]
        a = np.abs(tau)
        better = a > self.peak
        if better.any():
            self.peak[better] = a[better]
            self.peak_t[better] = (t_ns - self.t0_ns) * 1e-9
        if self.record:
            r = self.rows
            r['t'].append(t_ns)
            r['q'].append(result.q_rad[idx])
            r['qd'].append(result.qd_rad_s[idx])
            r['qdd'].append(result.qdd_rad_s2[idx])
            r['tau'].append(tau)
            r['terms'].append(self.terms_buf.copy())
            r['source'].append(result.source)
        if self.out is None:
            return
        enc = self.encoder
        self.out.write(self.topic_ns['effort_controller/commands'], FLOAT_ARRAY, t_ns, enc.effort(tau))
        if not self.state_schedule.due(t_ns * 1e-9):
            return  # as the node: ~/feedforward and ~/torque_terms at state_publish_rate_hz
        self.out.write(self.topic_ns['~/feedforward'], JOINT_STATE, t_ns,
                       enc.feedforward(t_ns, result.q_rad[idx], result.qd_rad_s[idx], tau))
        self.out.write(self.topic_ns['~/torque_terms'], FLOAT_ARRAY, t_ns, enc.terms(self.terms_buf))

    def _send(self, statuses: list[diagnostics.Status], t_ns: int) -> None:
        self.summary.diagnostics += 1
        if self.out is None:
            return
        self.out.write(self.topic_ns['/diagnostics'], DIAGNOSTICS, t_ns, diagnostic_array(statuses, t_ns))

    def series(self) -> ReplaySeries:
        r = self.rows
        n = len(self.joints)

        def stack(key: str) -> np.ndarray:
            return np.array(r[key], dtype=float).reshape(-1, n)

        terms = np.array(r['terms'], dtype=float).reshape(-1, len(TORQUE_TERMS), n)
        return ReplaySeries(self.joints, (self.t0_ns or 0) * 1e-9, np.array(r['t'], dtype=np.int64) * 1e-9,
                            stack('q'), stack('qd'), stack('qdd'), stack('tau'),
                            {name: terms[:, i, :] for i, name in enumerate(TORQUE_TERMS)}, list(r['source']),
                            list(self.summary.events), residual=self._residual_series())

    def _residual_series(self):
        if not self.residual_rows:
            return None
        t = np.array([row[0] for row in self.residual_rows])
        r = np.array([row[1] for row in self.residual_rows])
        return (t, r, self.contact.threshold_nm.copy(), self.pipeline.robot.joint_names, list(self.summary.contacts))


class _Loop:
    """replay_bag's per-message step, one message at a time (the general path)."""

    def __init__(self, bag: Path, stream: _Stream, rep: Replayer, out: BagWriter | None, with_inputs: bool,
                 summary: ReplaySummary, progress: _Progress) -> None:
        self.bag, self.stream, self.rep, self.out = bag, stream, rep, out
        self.with_inputs = with_inputs
        self.summary = summary
        self.progress = progress
        self.read = 0
        self.skipped = 0
        self.last_ns: int | None = None

    def message(self, topic: str, t_ns: int, raw: bytes, msg: Any = None) -> None:
        """One input message; `msg` is its decoded form if the caller has it already."""
        stream, summary = self.stream, self.summary
        name = stream.topics[topic]
        if msg is None:
            try:
                msg = stream.deserialize(raw, INPUTS[name])
            except Exception as err:  # noqa: BLE001 - one bad message; the rest may be fine
                self.skipped += 1
                if self.skipped == 1:
                    summary.warnings.append(f'message on {topic} at log time {t_ns * 1e-9:.6f} s cannot '
                                            f'be decoded ({err}): skipped')
                return
        self.read += 1
        self.rep.run_until(t_ns)
        if self.out is not None and self.with_inputs:
            self.out.write(topic, INPUTS[name], t_ns, raw)
        self.rep.feed(name, t_ns, msg)
        self.last_ns = t_ns
        self.progress.update(t_ns)

    def broke(self, err: Exception) -> None:
        """The storage broke mid-stream (truncated file, corrupt page or chunk): keep what was
        read, finish the cycles up to it, and say so."""
        where = (f'after {self.read} messages (log time {self.last_ns * 1e-9:.6f} s)' if self.last_ns is not None
                 else 'before any message')
        self.summary.damaged = f'reading {self.bag} failed {where}: {type(err).__name__}: {err}'


def default_output(bag: Path) -> Path:
    """Where a bag's replay goes by default: `<bag>_replay` beside it."""
    bag = Path(bag)
    name = bag.name[:-len(bag.suffix)] if bag.is_file() and bag.suffix else bag.name
    return bag.with_name(name + OUTPUT_SUFFIX)


def setup_from_options(options: ReplayOptions) -> NodeSetup:
    given: dict[str, Any] = {}
    if options.params_file is not None:
        given.update(load_params_file(options.params_file, options.namespace))
    given.update(options.parameters)
    try:
        return NodeSetup.from_values(given)
    except ReplayError:
        raise
    except Rv12lError as err:
        where = f' (from {options.params_file})' if options.params_file else ''
        raise ReplayError(f'{err}{where}') from err


def ignored_note(setup: NodeSetup) -> str | None:
    """The one-line warning for the given parameters torque_node does not declare (a misspelt
    name: the node ignores it and keeps the default), or None."""
    if not setup.ignored:
        return None
    return 'parameters not declared by torque_node (ignored, as the node does): ' + ', '.join(setup.ignored)


def replay_bag(bag: str | Path, output: str | Path | None = None, options: ReplayOptions | None = None,
               setup: NodeSetup | None = None) -> ReplaySummary:
    """Replay `bag` through the pipeline and write what torque_node would have published.

    Args:
        bag: A ROS 2 bag folder (sqlite3 or MCAP storage).
        output: The output bag folder, or an outputs.Target claimed for it; None writes none
            (summary and series only). Its storage file is named as `ros2 bag record` does
            (NAME/NAME_0.mcap); leftovers of killed replays beside it are removed and said in
            the summary's warnings.
        options: See ReplayOptions.
        setup: A prebuilt NodeSetup (else built from options' parameters).

    Returns:
        The summary; `damaged` is set when the bag broke off mid-way (then the output holds
        every cycle up to the last message read, and exit_status is 1).

    Raises:
        ReplayError: the bag or parameters cannot be used at all.
        outputs.OutputError: the output path is refused (outputs.claim: taken without force,
            not a bag, the input or around it). outputs.WriteFailed: the disk refused the bag.
    """
    options = options or ReplayOptions()
    bag = Path(bag)
    wall0 = time.perf_counter()
    topics = TopicMap(options.namespace, options.remaps)
    setup = setup or setup_from_options(options)
    summary = ReplaySummary(bag, Path(output) if output is not None else None, setup.joints)
    if (note := ignored_note(setup)) is not None:
        summary.warnings.append(note)
    target = None
    if output is not None:
        target = claim(output, BAG, options.force, inputs=[bag])
        summary.warnings.extend(target.notes)
    ts = _typestore()
    reader_box: list = []
    out = None
    try:
        stream = _open_bag(bag, topics, reader_box, ts, bulk=options.columnar)
        summary.damaged = stream.damaged
        summary.warnings.extend(stream.notes)
        if target is not None:
            out = BagWriter(target, options.storage or DEFAULT_STORAGE, ts)
        rep = Replayer(setup, topics, ts, out, summary, options.record)
        show = options.progress if options.progress is not None else sys.stderr.isatty()
        progress = _Progress(bool(show), stream.start_ns, stream.end_ns, bag.name)
        loop = _Loop(bag, stream, rep, out, options.with_inputs, summary, progress)
        runner = None
        # The columnar path computes rigid-body torques only: an identified model's friction
        # in the feedforward takes the general path.
        friction = setup.robot.friction is not None and rep.pipeline.config.friction_feedforward
        if options.columnar and not stream.damaged and not friction:
            from rv12l_dynamics.bags.columnar import ColumnarRunner, NotColumnar

            try:
                runner = ColumnarRunner(rep, out, options.with_inputs)
            except NotColumnar:
                runner = None
        if runner is not None:
            err = runner.run(stream.messages, stream.topics, loop)
            if err is not None:
                loop.broke(err)
            summary.columnar = {**runner.stats, 'seconds': dict(runner.seconds)}
        else:
            messages = iter(stream.messages)
            while True:
                try:
                    topic, t_ns, raw = next(messages)
                except StopIteration:
                    break
                except Exception as err:  # noqa: BLE001 - whatever the storage layer raises
                    loop.broke(err)
                    break
                loop.message(topic, t_ns, raw)
        read, skipped, last_ns = loop.read, loop.skipped, loop.last_ns
        if skipped > 1:
            summary.warnings.append(f'{skipped} undecodable messages skipped in all')
        summary.gaps = list(stream.gaps)
        lost = sum(g.lost_total or 0 for g in stream.gaps)
        if stream.gaps:
            gaps = summary.gaps_text()
            summary.damaged = f'{gaps}; {summary.damaged}' if summary.damaged else gaps
        if not summary.damaged and read + skipped + lost < stream.expected:
            summary.damaged = (f'the bag index lists {stream.expected} input messages but only '
                               f'{read + skipped} could be read (truncated storage file?)')
        if last_ns is not None:
            rep.finish(last_ns)
        progress.update(last_ns or 0, force=True)
        progress.close()
        if rep.t0_ns is not None:
            summary.t0_s = rep.t0_ns * 1e-9
        if rep.t0_ns is not None and rep.last_cycle_ns is not None:
            summary.duration_s = (rep.last_cycle_ns - rep.t0_ns) * 1e-9
        if summary.commands:
            summary.peak_torque_nm = {j: float(v) for j, v in zip(setup.joints, rep.peak)}
            summary.peak_time_s = {j: float(v) for j, v in zip(setup.joints, rep.peak_t)}
        limits = dict(zip(setup.robot.joint_names, setup.robot.limits.effort_nm.tolist()))
        if options.record:
            summary.series = rep.series()
            summary.series.effort_limit_nm = np.array([limits[j] for j in setup.joints])
            if len(summary.series.t_s) and tuple(setup.joints) == tuple(setup.robot.joint_names):
                from rv12l_dynamics.robot.ik import IKSolver, branch_label

                summary.start_branch = branch_label(IKSolver(setup.robot).geometric_branch(summary.series.q_rad[0]))
        if not summary.commands:
            summary.warnings.append(_no_command_reason(summary, topics))
        if out is not None:
            custom = {'rv12l_dynamics.replay_of': str(bag.name),
                      SUMMARY_KEY: summary_record(summary, {j: limits[j] for j in setup.joints})}
            plan = bag_custom_data(bag).get(PLAN_KEY)
            if plan is not None:  # a planned seam's account goes with its replay, for the report
                custom[PLAN_KEY] = plan
            if summary.damaged:
                custom['rv12l_dynamics.damaged'] = summary.damaged
            out.commit(custom)
            out = None
    except BaseException as err:
        if out is not None and is_write_failure(err):
            raise WriteFailed(f'cannot write output bag {target.path}: {failure_text(err)}') from err
        raise
    finally:
        if out is not None:
            out.abort()
        for r in reader_box:
            try:
                r.close()
            except Exception:  # noqa: BLE001 - a broken bag may fail to close too
                pass
    summary.wall_s = time.perf_counter() - wall0
    return summary


def bag_custom_data(bag: str | Path) -> dict[str, str]:
    """A bag's metadata custom_data (rosbag2 format 6+), {} when it has none or is unreadable."""
    import yaml

    try:
        meta = yaml.safe_load((Path(bag) / 'metadata.yaml').read_text(encoding='utf-8'))
        return dict(((meta or {}).get('rosbag2_bagfile_information') or {}).get('custom_data') or {})
    except (OSError, yaml.YAMLError, ValueError, AttributeError, TypeError):
        return {}


def _no_command_reason(summary: ReplaySummary, topics: TopicMap) -> str:
    """Why a replay commanded nothing, in one line."""
    states = summary.inputs['joint_states']
    if not states:
        return (f'no effort command in {summary.cycles} cycle(s): the bag has no joint_states on '
                f'{topics["joint_states"]}, and torque_node commands only once it knows the arm\'s measured '
                'state (record joint_states with the seam; `rv12l plan -o` writes the ideal tracking)')
    if summary.rejected['joint_states'] >= states:
        return (f'no effort command in {summary.cycles} cycle(s): all {states} joint_states were rejected '
                '(the first rejection is the warning above)')
    return (f'no effort command in {summary.cycles} cycle(s) from {states} joint_states: see the warnings '
            'above for why torque_node held its output')


def summary_record(summary: ReplaySummary, effort_limit_nm: Mapping[str, float]) -> str:
    """The replay's account as JSON for the output bag's metadata (SUMMARY_KEY): t0 (ns),
    cycle counts, inputs and rejections per input, the effort limits (N m per joint), and every
    event as the node's /diagnostics KeyValues carry it (diagnostics.event_values; read back by
    recording.event_from_values)."""
    import json

    return json.dumps({'effort_limit_nm': dict(effort_limit_nm), 'start_branch': summary.start_branch,
        't0_ns': round(summary.t0_s * 1e9), 'cycles': summary.cycles, 'commands': summary.commands,
        'clamped_cycles': summary.clamped_cycles, 'stale_cycles': summary.stale_cycles,
        'inputs': dict(summary.inputs), 'rejected': dict(summary.rejected),
        'contacts': [{'onset_s': c.onset_s, 'detected_s': c.detected_s, 'joints': list(c.joints),
                      'force_base_n': c.wrench_base[:3].tolist()} for c in summary.contacts],
        'events': [dict(diagnostics.event_values(e)) for e in summary.events]}, separators=(',', ':'))


# -- folders ------------------------------------------------------------------------------

def find_bags(folder: str | Path) -> list[Path]:
    """The bags in a folder (sub-folders with a metadata.yaml), not the replays of them."""
    folder = Path(folder)
    bags = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith('.') or not (p / 'metadata.yaml').is_file():
            continue
        if p.name.endswith(OUTPUT_SUFFIX) or 'rv12l_dynamics.replay_of' in (p / 'metadata.yaml').read_text(
                encoding='utf-8', errors='replace'):
            continue
        bags.append(p)
    return bags


@dataclass
class BagFailure:
    """A bag of a folder that could not be replayed (or whose output could not be written)."""

    bag: Path
    output: Path | None
    message: str
    exit_status: int = 2

    def __str__(self) -> str:
        return f'{self.bag.name}: {self.message}'

    def row(self) -> dict[str, Any]:
        return {'bag': self.bag.name, 'output': str(self.output or ''), 'error': self.message}


TABLE_HEADER = 'bag,output,cycles,duration_s,jumps'
TABLE = table_kind(TABLE_HEADER)
"""A folder replay's summary table: replaced only with --force (one of ours), another file never."""


def _replay_one(args: tuple[Path, Path | None, ReplayOptions]) -> ReplaySummary | BagFailure:
    bag, output, options = args
    try:
        return replay_bag(bag, output, options)
    except Rv12lError as err:
        return BagFailure(bag, output, str(err), getattr(err, 'exit_status', 2))


_STOPPED = None
"""In a pool worker of replay_folder: the Event its parent sets when it was interrupted."""


def _worker_start(stopped, pids) -> None:
    """A pool worker ignores SIGINT except while it replays a bag (_replay_in_worker): a Ctrl-C
    between two bags would end it with a traceback of its own. It tells its parent its pid
    (`pids`, a queue), which the parent signals when it is interrupted alone."""
    import signal

    global _STOPPED
    _STOPPED = stopped
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pids.put(os.getpid())


def _replay_in_worker(args: tuple[Path, Path | None, ReplayOptions]) -> ReplaySummary | BagFailure:
    """_replay_one in a pool worker: a SIGINT (a terminal's Ctrl-C reaches every worker, the parent
    passes on one it got alone) stops the bag, its partial output removed; once the parent was
    interrupted, a bag already handed to this worker is not begun."""
    import signal

    from rv12l_dynamics.entry_points import interrupt_once

    signal.signal(signal.SIGINT, interrupt_once)  # (a second one must not cut the cleanup short)
    try:
        # (after the handler: the parent sets the event before it signals the workers)
        if _STOPPED is not None and _STOPPED.is_set():
            raise KeyboardInterrupt
        return _replay_one(args)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def replay_folder(folder: str | Path, options: ReplayOptions | None = None, workers: int | None = None,
                  table: str | Path | None = None, output_dir: str | Path | None = None
                  ) -> tuple[list[ReplaySummary], list[BagFailure], Path | None]:
    """Replay every bag of `folder` in parallel (one process per core), each to <bag>_replay
    in `output_dir` (made if missing; default: `folder`, beside the bag); write the summary
    table (CSV) to `table` (default <output_dir>/replay_summary.csv).

    Returns (summaries, failures, table path or None when it could not be written). A bag
    that cannot be replayed, or whose output the disk refuses, is a failure (a row of the
    table with its error), not a stop for the others; so is a table the disk refuses.

    Raises:
        ReplayError: no folder or no bags in it. outputs.OutputError: `table` or `output_dir`
            is refused (outputs.output_folder: a bag of the folder or inside one).
    """
    from concurrent.futures import ProcessPoolExecutor
    import csv

    folder = Path(folder)
    if not folder.is_dir():
        raise ReplayError(f'folder not found: {folder}')
    bags = find_bags(folder)
    if not bags:
        raise ReplayError(f'no ROS 2 bags (folders with a metadata.yaml) in {folder}')
    options = options or ReplayOptions()
    # A progress bar per worker would interleave on one terminal.
    options = replace(options, progress=False, record=False)
    if options.params_file is not None:
        setup_from_options(options)  # a bad params file is one error, not one per bag
    into = folder if output_dir is None else output_folder(output_dir, inputs=bags)
    jobs = [(b, into / default_output(b).name, options) for b in bags]
    # Checked before the run: a --table naming a file of the user's is refused at once.
    table_target = claim(table if table is not None else into / 'replay_summary.csv', TABLE, options.force,
                         inputs=bags, others=[('bag output', j[1]) for j in jobs])
    workers = workers or min(len(bags), os.cpu_count() or 1)
    if workers == 1:
        results = [_replay_one(j) for j in jobs]
    else:
        # Interrupted (Ctrl-C, or SIGINT to this process alone), the workers stop the bags they
        # replay and begin no other: before, those queued still ran to the end, writing (with
        # --force, replacing) outputs after the interrupt and holding the exit back for them.
        import multiprocessing
        import signal

        import queue

        context = multiprocessing.get_context()
        stopped, pids = context.Event(), context.Queue()
        with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_start,
                                 initargs=(stopped, pids)) as pool:
            try:
                results = list(pool.map(_replay_in_worker, jobs))
            except KeyboardInterrupt:
                stopped.set()
                while True:  # the workers started so far (each put its pid as it started)
                    try:
                        pid = pids.get(timeout=0.05)
                    except queue.Empty:
                        break
                    try:
                        os.kill(pid, signal.SIGINT)
                    except ProcessLookupError:
                        pass
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    summaries = [r for r in results if isinstance(r, ReplaySummary)]
    errors = [r for r in results if isinstance(r, BagFailure)]
    rows = [r.row() for r in results]
    keys = {k for r in rows for k in r}
    first = TABLE_HEADER.split(',')
    peaks = [k for r in rows for k in r if k.startswith('peak_nm.')]
    columns = first + sorted(k for k in keys if k.startswith('jumps.')) \
        + list(dict.fromkeys(peaks)) + ['speed_x', 'damaged'] + (['error'] if errors else [])
    try:
        with staged(table_target) as tmp, tmp.open('w', newline='', encoding='utf-8') as f:
            w = csv.DictWriter(f, fieldnames=columns, restval='')
            w.writeheader()
            w.writerows(rows)
    except WriteFailed as err:
        errors.append(BagFailure(table_target.path, None, str(err), err.exit_status))
        return summaries, errors, None
    return summaries, errors, table_target.path


def format_table(summaries: Sequence[ReplaySummary]) -> str:
    """The folder summary as a fixed-width text table: jumps per seam, peak torques (N m)."""
    if not summaries:
        return '(no bags replayed)'
    joints = summaries[0].joint_names
    head = ['bag', 'duration_s', 'jumps', 'by kind'] + [f'{j} N m' for j in joints] + ['status']
    rows = []
    for s in summaries:
        kinds = ' '.join(f'{k}:{v}' for k, v in sorted(s.jumps_by_kind.items())) or '-'
        rows.append([s.bag.name, f'{s.duration_s:.2f}', str(len(s.events)), kinds]
                    + [f'{s.peak_torque_nm.get(j, 0.0):.1f}' for j in joints]
                    + ['DAMAGED' if s.damaged else 'ok'])
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    return '\n'.join('  '.join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows])


def read_messages(bag: str | Path, topics: Sequence[str] | None = None) -> list[tuple[str, int, bytes]]:
    """Every message of a bag as (topic, log time ns, raw CDR bytes), sorted: for comparing bags."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)], default_typestore=_typestore()) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        out = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages(connections=conns)]
    return sorted(out, key=lambda m: (m[1], m[0]))


__all__ = ['ReplayError', 'BagFailure', 'ReplayOptions', 'ReplaySummary', 'ReplaySeries', 'NodeSetup', 'TopicMap',
           'Replayer', 'replay_bag', 'replay_folder', 'find_bags', 'format_table', 'load_params_file',
           'parse_param', 'parse_remap', 'resolve_name', 'default_output', 'read_messages']
