"""A welding program: which start configuration to hold across seams and air moves.

The advisor answers the paper's question for one seam. A program is a sequence of seams with
air moves between them, and the start configuration that is best for one seam alone can force
a reconfiguration (a wrist flip, an elbow change: the arm's big travel through the air, or a
jump if it happened on a seam) before the next. This module plans every seam from every IK
solution of its start pose (each branch and each whole turn of joints 4 and 6, as the
advisor does), then searches the ladder graph of those starts (one rung per seam, an air
move for every pair of consecutive starts) for the sequence that, in order of priority:

1. welds every seam without a jump (only starts the advisor calls ok are rungs);
2. reconfigures the fewest times in the air moves (a change of branch label);
3. has the fewest jump-detector warnings, then the smallest torque steps;
4. takes the least time (air moves at a share of the URDF speed limits).

The costs are tuples added along the path and compared lexicographically, so the dynamic
program over the rungs finds the exact optimum in O(seams x starts^2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.planning.advisor import BranchReport, _score, branch_report
from rv12l_dynamics.planning.planner import PlanningError, Trajectory, plan_cartesian, plan_joint
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.ik import IKError, IKSolver
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg
from rv12l_dynamics.textfile import DuplicateKeyError, load_strict_yaml, read_text

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.robot.model import RobotModel

QUINTIC_PEAK_SPEED = 1.875
"""Peak of ds/dtau for the quintic rest-to-rest s(tau): an air move of joint travel d (rad) in
T (s) peaks at 1.875 d / T (rad/s)."""

MIN_AIR_MOVE_S = 0.5
"""Shortest air move (s), however short the travel."""

MAX_SEAMS = 200
"""Most seams in one program: each is planned from every start (about 1-2 s of CPU per seam
here), so a program file of thousands is refused up front rather than run for hours."""

MAX_SAMPLES_PER_SEAM = 100_000
"""Most samples (duration_s / dt_s) per seam: 1000 s at 10 ms."""

AIR_MOVE_STRETCH = 1.2
"""An air move over a drive's torque or the detector's acceleration limit is made this much
longer, and again, until it is within them."""


class ProgramError(InputError):
    """A program that cannot be planned: one line naming the segment and the reason."""


@dataclass(frozen=True)
class Seam:
    """One seam of the program: poses 4x4 (m, relative to the base), welded at speed_m_s (or
    in duration_s), with the process wrench (N, N m on the tool, `wrench_frame` axes)."""

    name: str
    start_pose: np.ndarray
    end_pose: np.ndarray
    via_poses: tuple[np.ndarray, ...] = ()
    duration_s: float = 0.0
    wrench: tuple[float, ...] | None = None
    wrench_frame: str = 'tool'

    @property
    def length_m(self) -> float:
        pts = [self.start_pose, *self.via_poses, self.end_pose]
        return float(sum(np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(pts, pts[1:])))


@dataclass(frozen=True)
class Program:
    """Seams welded in order; air moves between them at air_speed_share of the joints' URDF
    speed limits; motion sampled every dt_s (s). home_rad: where the arm starts and ends (an
    air move to the first seam and from the last), or None."""

    seams: tuple[Seam, ...]
    dt_s: float = 0.01
    air_speed_share: float = 0.5
    home_rad: np.ndarray | None = None


@dataclass
class Candidate:
    """One start configuration of one seam, planned."""

    index: int
    traj: Trajectory
    report: BranchReport

    @property
    def branch(self) -> str:
        return self.report.branch

    @property
    def end_branch(self) -> str:
        return self.traj.branches[-1]

    @property
    def label(self) -> str:
        turns = ''.join(f' j{j + 1}{t:+d}' for j, t in enumerate(self.report.turns) if t)
        return f'#{self.index} {self.branch}{turns}'


@dataclass
class SeamChoice:
    """The start chosen for one seam, why, and the alternatives it beat."""

    seam: Seam
    chosen: Candidate
    alone_best: Candidate | None
    reason: str
    alternatives: list[str] = field(default_factory=list)


@dataclass
class ProgramPlan:
    """The planned program: a choice per seam, the air moves, and the whole motion."""

    choices: list[SeamChoice]
    air_moves: list[Trajectory]
    reconfigurations: int
    greedy_reconfigurations: int | None
    """Reconfigurations if each seam took its best start alone (the advisor's pick); None when
    some seam has no ok start."""
    trajectory: Trajectory
    """The whole program as one trajectory (air, seam, air, seam, ...), from t = 0."""
    segments: list[tuple[str, float, float]]
    """(segment name, start s, end s) along `trajectory`."""
    kinds: list[str] = field(default_factory=list)
    """'seam' or 'air' per segment."""
    warnings: list[str] = field(default_factory=list)
    """What the user should know about the whole motion (a singular home, detector findings)."""
    robot_links: tuple[str, str] = ('base_link', 'tool0')
    """(base link, tool link) of the robot: the frames a wrench may be given in."""

    effort_limits_nm: np.ndarray = field(default_factory=lambda: np.ones(1))

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    def as_dict(self) -> dict[str, Any]:
        return {
            'duration_s': self.duration_s, 'reconfigurations': self.reconfigurations,
            'greedy_reconfigurations': self.greedy_reconfigurations,
            'segments': [{'name': n, 'kind': k, 'start_s': a, 'end_s': b}
                         for (n, a, b), k in zip(self.segments, self.kinds)],
            'warnings': self.warnings,
            'seams': [{'name': c.seam.name, 'start': c.chosen.index, 'branch': c.chosen.branch,
                       'turns': list(c.chosen.report.turns), 'q0_rad': c.chosen.traj.q[0].tolist(),
                       'alone_best': None if c.alone_best is None else c.alone_best.index,
                       'reason': c.reason, 'alternatives': c.alternatives,
                       'peak_torque_share': float(np.max(c.chosen.report.peak_torque_nm / self.effort_limits_nm)),
                       'detector_warnings': c.chosen.report.detector_warnings}
                      for c in self.choices]}


def candidates(robot: RobotModel, seam: Seam, dt_s: float, solver: IKSolver, dyn: InverseDynamics
               ) -> list[Candidate]:
    """The seam planned from every IK solution of its start pose, each evaluated as the
    advisor evaluates a start (advisor.branch_report: the planner's jumps and the shared
    jump detector)."""
    try:
        sols = solver.solve(seam.start_pose)
    except IKError as err:
        raise ProgramError(f'seam {seam.name}: start pose: {err}') from err
    out = []
    for i, sol in enumerate(sols):
        try:
            traj = plan_cartesian(robot, seam.start_pose, seam.end_pose, seam.duration_s, dt_s, q_start=sol.q,
                                  via=list(seam.via_poses), solver=solver)
        except (IKError, PlanningError) as err:
            raise ProgramError(f'seam {seam.name}: {err}') from err
        report = branch_report(robot, traj, i, sol.turns, seam.wrench, seam.wrench_frame, dyn=dyn)
        report.branch = sol.label
        out.append(Candidate(i, traj, report))
    return out


def air_move_s(robot: RobotModel, q_from: np.ndarray, q_to: np.ndarray, speed_share: float) -> float:
    """Duration (s) of the quintic air move whose fastest joint peaks at speed_share of its
    URDF limit."""
    travel = np.abs(np.asarray(q_to) - np.asarray(q_from))
    return max(MIN_AIR_MOVE_S, float(np.max(QUINTIC_PEAK_SPEED * travel / (speed_share * robot.limits.velocity_rad_s))))


def _rung_cost(c: Candidate, effort_nm: np.ndarray, dt_s: float) -> tuple:
    # The largest torque change from one sample to the next, as a share of the joint's limit,
    # to 0.1 %: round-off must not decide between starts that are alike.
    step = round(float(np.max(c.report.peak_torque_rate_nm_s * dt_s / effort_nm)), 3)
    return (0, c.report.detector_warnings, step, 0.0)


def _edge_cost(robot: RobotModel, a: Candidate | None, q_a: np.ndarray, b_q: np.ndarray, b_label: str,
               a_label: str | None, speed_share: float) -> tuple:
    reconfigure = int(a_label is not None and a_label != b_label)
    return (reconfigure, 0, 0.0, air_move_s(robot, q_a, b_q, speed_share))


def _add(x: tuple, y: tuple) -> tuple:
    return tuple(a + b for a, b in zip(x, y))


def plan_program(robot: RobotModel, program: Program, progress=None) -> ProgramPlan:
    """Plan the program (see the module's docstring). Raises ProgramError naming the segment:
    an unreachable pose, a seam no start welds without a jump. progress(i, n, name) is called
    before each seam is planned."""
    if not program.seams:
        raise ProgramError('the program has no seams')
    solver = IKSolver(robot)
    dyn = InverseDynamics(robot)
    effort = robot.limits.effort_nm
    rungs: list[list[Candidate]] = []
    alone: list[Candidate | None] = []
    for i, seam in enumerate(program.seams):
        if progress is not None:
            progress(i, len(program.seams), seam.name)
        cands = candidates(robot, seam, program.dt_s, solver, dyn)
        ranking = sorted(range(len(cands)), key=lambda i: _score(cands[i].report, robot.limits))
        ok = [cands[i] for i in ranking if cands[i].report.ok]
        if not ok:
            causes = sorted({j['cause'] for c in cands for j in c.report.jumps}
                            | {d['kind'] for c in cands for d in c.report.detections if d['severity'] == 'ERROR'})
            raise ProgramError(f'seam {seam.name}: no start configuration welds it without a jump '
                               f'({len(cands)} tried; {", ".join(causes) or "see rv12l plan --advise"})')
        alone.append(ok[0])
        rungs.append(ok)
    # Dynamic program over the ladder: best[i][j] = (cost, previous j) of reaching start j of
    # seam i, the cost a tuple (reconfigurations, warnings, torque steps, time).
    home = program.home_rad
    share = program.air_speed_share
    best: list[list[tuple[tuple, int | None]]] = []
    for i, rung in enumerate(rungs):
        row = []
        for c in rung:
            own = _add(_rung_cost(c, effort, program.dt_s), (0, 0, 0.0, c.traj.duration_s))
            if i == 0:
                into = (0, 0, 0.0, 0.0) if home is None else _edge_cost(robot, None, home, c.traj.q[0], c.branch,
                                                                         None, share)
                row.append((_add(into, own), None))
                continue
            options = []
            for k, p in enumerate(rungs[i - 1]):
                edge = _edge_cost(robot, p, p.traj.q[-1], c.traj.q[0], c.branch, p.end_branch, share)
                options.append((_add(_add(best[i - 1][k][0], edge), own), k))
            row.append(min(options, key=lambda o: o[0]))
        best.append(row)
    j = min(range(len(rungs[-1])), key=lambda k: best[-1][k][0])
    chosen_idx = [0] * len(rungs)
    for i in range(len(rungs) - 1, -1, -1):
        chosen_idx[i] = j
        j = best[i][j][1] if best[i][j][1] is not None else 0
    chosen = [rungs[i][j] for i, j in enumerate(chosen_idx)]
    reconf = sum(a.end_branch != b.branch for a, b in zip(chosen, chosen[1:]))
    greedy = sum(a.end_branch != b.branch for a, b in zip(alone, alone[1:]))
    choices = [_explain(program.seams[i], chosen, alone, rungs, i) for i in range(len(chosen))]
    return _assemble(robot, program, choices, reconf, greedy)


def _explain(seam: Seam, chosen: list[Candidate], alone: list[Candidate], rungs: list[list[Candidate]],
             i: int) -> SeamChoice:
    c, a = chosen[i], alone[i]
    before = chosen[i - 1] if i else None
    after = chosen[i + 1] if i + 1 < len(chosen) else None
    why = ['welds the seam without a jump']
    if before is not None:
        why.append('keeps the branch of the seam before (no reconfiguration in the air move)'
                   if before.end_branch == c.branch else
                   f'needs a reconfiguration from {before.end_branch} (no start of this seam in that branch welds it)')
    if c is a:
        why.append("and is this seam's best start alone")
    else:
        why.append(f'instead of its best start alone {a.label}, which {_why_not(a, c, before, after)}')
    alternatives = [f'{o.label}: {_why_not(o, c, before, after)}' for o in rungs[i] if o is not c]
    return SeamChoice(seam, c, a, f'{c.label}: ' + ', '.join(why), alternatives)


def _why_not(o: Candidate, c: Candidate, before: Candidate | None, after: Candidate | None) -> str:
    """Why start `o` of a seam lost to the chosen `c`, in the engineer's terms."""
    if (before is not None and before.end_branch != o.branch) or (after is not None and o.end_branch != after.branch):
        return 'would reconfigure in an air move'
    if o.report.detector_warnings > c.report.detector_warnings:
        return f'has {o.report.detector_warnings} jump-detector warnings against {c.report.detector_warnings}'
    if o.report.turns != c.report.turns:
        return 'is a whole turn of a wrist joint away (longer air moves)'
    return 'has larger torque steps or longer air moves'


def _assemble(robot: RobotModel, program: Program, choices: list[SeamChoice], reconf: int, greedy: int
              ) -> ProgramPlan:
    """The whole motion: air moves and seams end to end, one time axis from 0."""
    dt = program.dt_s
    parts: list[tuple[str, Trajectory]] = []
    q_prev = program.home_rad
    for k, ch in enumerate(choices):
        traj = ch.chosen.traj
        if q_prev is not None:
            parts.append((f'air move to {ch.seam.name}', _air(robot, q_prev, traj.q[0], program)))
        parts.append((ch.seam.name, traj))
        q_prev = traj.q[-1]
    if program.home_rad is not None:
        parts.append(('air move home', _air(robot, q_prev, program.home_rad, program)))
    t, q, qd, qdd, tau, branches, segments, kinds = [], [], [], [], [], [], [], []
    offset = 0.0
    dyn = InverseDynamics(robot)
    for name, traj in parts:
        skip = 1 if t else 0  # a segment starts where the one before ended: one sample
        seam = next((c.seam for c in choices if c.seam.name == name), None)
        torques = traj.tau if traj.tau is not None else dyn.torque_batch(traj.q, traj.qd, traj.qdd)
        t.append(traj.t_s[skip:] + offset)
        for acc, arr in ((q, traj.q), (qd, traj.qd), (qdd, traj.qdd), (tau, torques)):
            acc.append(arr[skip:])
        branches += traj.branches[skip:]
        segments.append((name, offset, offset + traj.duration_s))
        kinds.append('seam' if seam is not None else 'air')
        offset += traj.duration_s
    air = [tr for (name, tr), kind in zip(parts, kinds) if kind == 'air']
    whole = Trajectory(np.concatenate(t), np.vstack(q), np.vstack(qd), np.vstack(qdd), robot.joint_names,
                       branches, [], None, 'program', np.vstack(tau))
    warnings = []
    if program.home_rad is not None:
        from rv12l_dynamics.robot.kinematics import Kinematics

        sigma = Kinematics(robot).closeness(program.home_rad).sigma_min
        if sigma < 0.05:
            warnings.append(f'home_deg is near a singularity (smallest singular value of the Jacobian {sigma:.3g}): '
                            'the jump detector will warn there; a home with the wrist and elbow bent avoids it')
    found = whole.detect(robot)
    for level in ('ERROR', 'WARN'):
        hits = [e for e in found if e.severity.name == level]
        if hits:
            where = '; '.join(f'{e.kind.value}{" (" + e.joint + ")" if e.joint else ""} at {e.t_s:.2f} s'
                              f' ({_segment_at(segments, e.t_s)})' for e in hits[:4])
            warnings.append(f'the jump detector finds {len(hits)} {level}(s) along the whole program: {where}'
                            + (' ...' if len(hits) > 4 else ''))
    return ProgramPlan(choices, air, reconf, greedy, whole, segments, kinds=kinds, warnings=warnings,
                       robot_links=(robot.base_link, robot.tool_link), effort_limits_nm=robot.limits.effort_nm.copy())


def _segment_at(segments: list[tuple[str, float, float]], t_s: float) -> str:
    return next((name for name, a, b in segments if a <= t_s <= b), 'after the end')


def _air(robot: RobotModel, q_from: np.ndarray, q_to: np.ndarray, program: Program) -> Trajectory:
    """The air move, stretched until its torques are within the drives' limits and its
    accelerations within the jump detector's (a fast share of the speed limits may ask more)."""
    from rv12l_dynamics.engine.jumps import JumpThresholds

    acc = JumpThresholds.for_robot(robot).acceleration_rad_s2
    acc_limit = np.array([acc[n] for n in robot.joint_names])
    duration = air_move_s(robot, q_from, q_to, program.air_speed_share)
    dyn = InverseDynamics(robot)
    for _ in range(40):
        duration = math.ceil(duration / program.dt_s - 1e-9) * program.dt_s
        traj = plan_joint(robot, q_from, q_to, duration, program.dt_s)
        traj.tau = dyn.torque_batch(traj.q, traj.qd, traj.qdd)
        if (np.all(np.abs(traj.tau) <= robot.limits.effort_nm)
                and np.all(np.abs(traj.qdd) <= acc_limit)):
            return traj
        duration *= AIR_MOVE_STRETCH
    raise ProgramError('an air move cannot be made within the drives\' torque limits (the arm cannot hold '
                       'its own weight at its end): check the payload and the poses')


PROGRAM_KEYS = {'dt_s', 'air_speed_share', 'home_deg', 'seams'}
SEAM_KEYS = {'name', 'start', 'end', 'via', 'speed_m_s', 'duration_s', 'wrench'}


def _pose(where: str, value: Any) -> np.ndarray:
    if not isinstance(value, dict) or set(value) != {'xyz_m', 'aot_deg'}:
        raise ProgramError(f'{where}: a pose is {{xyz_m: [X, Y, Z], aot_deg: [A, O, T]}} (m, deg), got {value!r}')
    xyz = _numbers(f'{where}: xyz_m', value['xyz_m'], 3, 'm')
    aot = _numbers(f'{where}: aot_deg', value['aot_deg'], 3, 'deg')
    return pose_from_xyz_aot_deg(xyz, aot)


def _float(value: Any) -> float | None:
    """A number from YAML (load_strict_yaml reads 5e-3 as one); a string (a quoted "0.3") and
    a boolean are not numbers."""
    if isinstance(value, bool):
        return None
    return float(value) if isinstance(value, (int, float)) else None


def _quoted(value: Any) -> str:
    """What a refusal adds when a number was written as a string."""
    strings = isinstance(value, str) or (isinstance(value, list) and any(isinstance(v, str) for v in value))
    return ' (a quoted string: write the number without quotes)' if strings else ''


def _number(where: str, value: Any, low: float, high: float, unit: str) -> float:
    x = _float(value)
    if x is None or not math.isfinite(x) or not (low < x <= high):
        raise ProgramError(f'{where}: must be a number in ({low:g}, {high:g}] {unit}, got {value!r}{_quoted(value)}')
    return x


def _numbers(where: str, value: Any, n: int, unit: str) -> list[float]:
    xs = [_float(v) for v in value] if isinstance(value, list) else []
    if len(xs) != n or any(x is None or not math.isfinite(x) for x in xs):
        raise ProgramError(f'{where}: must be {n} finite numbers ({unit}), got {value!r}{_quoted(value)}')
    return xs


def program_from_dict(doc: Any, robot: RobotModel) -> Program:
    """A Program from a program file's contents; each mistake one line naming the segment."""
    if not isinstance(doc, dict):
        raise ProgramError('a program file is a mapping with a `seams:` list')
    unknown = set(doc) - PROGRAM_KEYS
    if unknown:
        raise ProgramError(f'unknown program keys {sorted(unknown)} (known: {sorted(PROGRAM_KEYS)})')
    seams_doc = doc.get('seams')
    if not isinstance(seams_doc, list) or not seams_doc:
        raise ProgramError('`seams:` must be a non-empty list of seams')
    if len(seams_doc) > MAX_SEAMS:
        raise ProgramError(f'{len(seams_doc)} seams: at most {MAX_SEAMS} in one program (split it: each seam is '
                           'planned from every start configuration)')
    dt = _number('dt_s', doc.get('dt_s', 0.01), 0.0, 1.0, 's')
    share = _number('air_speed_share', doc.get('air_speed_share', 0.5), 0.0, 1.0, '')
    home = doc.get('home_deg')
    if home is not None:
        home = np.radians(np.array(_numbers('home_deg', home, robot.nq, 'deg')))
        lim = robot.limits
        if np.any(home < lim.lower_rad) or np.any(home > lim.upper_rad):
            raise ProgramError('home_deg: outside the joint limits')
    seams, names = [], set()
    for i, s in enumerate(seams_doc):
        where = f'seam {i + 1}'
        if not isinstance(s, dict):
            raise ProgramError(f'{where}: a seam is a mapping (name, start, end, speed_m_s or duration_s)')
        name = str(s.get('name', f'seam_{i + 1}'))
        if name.startswith('air move'):
            raise ProgramError(f'{where}: a seam name may not start with "air move" (the air moves are named so)')
        where = f'seam {name}'
        if name in names:
            raise ProgramError(f'{where}: a second seam of that name')
        names.add(name)
        unknown = set(s) - SEAM_KEYS
        if unknown:
            raise ProgramError(f'{where}: unknown keys {sorted(unknown)} (known: {sorted(SEAM_KEYS)})')
        for key in ('start', 'end'):
            if key not in s:
                raise ProgramError(f'{where}: no {key} pose')
        start, end = _pose(f'{where}: start', s['start']), _pose(f'{where}: end', s['end'])
        vias = s.get('via') or []
        if not isinstance(vias, list):
            raise ProgramError(f'{where}: via must be a list of poses')
        via = tuple(_pose(f'{where}: via {k + 1}', v) for k, v in enumerate(vias))
        seam = Seam(name, start, end, via)
        if ('speed_m_s' in s) == ('duration_s' in s):
            raise ProgramError(f'{where}: give one of speed_m_s (welding speed, m/s) or duration_s (s)')
        if 'speed_m_s' in s:
            speed = _number(f'{where}: speed_m_s', s['speed_m_s'], 0.0, 5.0, 'm/s')
            if seam.length_m <= 0:
                raise ProgramError(f'{where}: start and end are the same point: give duration_s')
            # The quintic time law peaks at 1.875 times the mean speed: the cap is the peak.
            duration = QUINTIC_PEAK_SPEED * seam.length_m / speed
        else:
            duration = _number(f'{where}: duration_s', s['duration_s'], 0.0, 3600.0, 's')
        wrench, frame = None, 'tool'
        if s.get('wrench') is not None:
            w = s['wrench']
            if not isinstance(w, dict) or not set(w) <= {'force_n', 'torque_nm', 'frame'}:
                raise ProgramError(f'{where}: wrench is {{force_n: [..], torque_nm: [..], frame: tool|base}}')
            vec = [*_numbers(f'{where}: wrench force_n', w.get('force_n', [0, 0, 0]), 3, 'N'),
                   *_numbers(f'{where}: wrench torque_nm', w.get('torque_nm', [0, 0, 0]), 3, 'N m')]
            frame = w.get('frame', 'tool')
            if frame not in ('tool', 'base'):
                raise ProgramError(f'{where}: wrench frame must be tool or base, got {frame!r}')
            wrench = tuple(float(x) for x in vec)
        seams.append(Seam(name, start, end, via, duration, wrench, frame))
    for s in seams:
        if s.duration_s / dt < 2:
            raise ProgramError(f'seam {s.name}: {s.duration_s:g} s is shorter than two samples of dt_s {dt:g} s')
        if s.duration_s / dt > MAX_SAMPLES_PER_SEAM:
            raise ProgramError(f'seam {s.name}: {s.duration_s:g} s is {s.duration_s / dt:.7g} samples of dt_s '
                               f'{dt:g} s; at most {MAX_SAMPLES_PER_SEAM} (a larger dt_s, or a faster speed_m_s)')
    frames = {s.wrench_frame for s in seams if s.wrench is not None}
    if len(frames) > 1:
        raise ProgramError('the seams\' wrenches are given in different frames: give them all in tool or all in base')
    return Program(tuple(seams), dt, share, home)


def load_program(path: str | Path, robot: RobotModel) -> Program:
    """Read a program file (YAML); a missing file or bad YAML is one line."""
    import yaml

    path = Path(path)
    try:
        doc = load_strict_yaml(read_text(path))
    except FileNotFoundError as err:
        raise ProgramError(f'{path}: no such program file') from err
    except OSError as err:
        raise ProgramError(f'{path}: not a readable YAML program ({err.strerror})') from err
    except DuplicateKeyError as err:
        raise ProgramError(f'{path}: {err}') from err
    except yaml.YAMLError as err:
        raise ProgramError(f'{path}: not a readable YAML program ({str(err).splitlines()[0]})') from err
    try:
        return program_from_dict(doc, robot)
    except ProgramError as err:
        raise ProgramError(f'{path}: {err}') from err
