"""Joint trajectories sampled the way ros2_controllers' joint_trajectory_controller does, without ROS."""

from __future__ import annotations

import array
from dataclasses import dataclass
from enum import IntEnum
import math
import struct
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

DEFAULT_MAX_POINTS = 100_000
"""Largest number of points a trajectory may have; set() precomputes 6 x n floats per point
and takes about 1.5 ms per 1000 points, so a huge one would stall the thread calling it."""


class TrajectoryError(InputError):
    """A joint trajectory that cannot be executed, or a sample time that is not a number."""


class LimitsError(TrajectoryError):
    """A valid trajectory that leaves the position limits or moves faster than allowed
    (check_limits()); `traj` is the validated trajectory, for naming what its points do."""

    def __init__(self, message: str, traj: JointTrajectoryData | None) -> None:
        super().__init__(message)
        self.traj = traj


@dataclass(frozen=True)
class JointTrajectoryData:
    """A trajectory_msgs/JointTrajectory as plain numbers, built by the ROS node.

    Attributes:
        joint_names: Names of the trajectory's columns, in any order.
        start_time_s: header.stamp, s; 0.0 means "when received" (the `now_s` given to set()).
        time_from_start_s: (P,) each point's time_from_start, s, strictly increasing, >= 0.
        positions: (P, n) rad, or one sequence per point as the message holds them.
        velocities: (P, n) rad/s, per-point sequences, or None / empty when not given.
        accelerations: (P, n) rad/s^2, per-point sequences, or None / empty when not given.
    """

    joint_names: tuple[str, ...]
    start_time_s: float
    time_from_start_s: np.ndarray
    positions: np.ndarray | Sequence[Sequence[float]]
    velocities: np.ndarray | Sequence[Sequence[float]] | None = None
    accelerations: np.ndarray | Sequence[Sequence[float]] | None = None


class Phase(IntEnum):
    """Where a sample time lies relative to the trajectory.

    BEFORE_START: before the trajectory became active; the state given to set() is held
      (position, zero velocity and acceleration), as JTC holds position.
    ACTIVE: on the way to a point (the approach from the start state, or between points).
    FINISHED: at or after the last point; its position is held with zero velocity.
    """

    BEFORE_START = 0
    ACTIVE = 1
    FINISHED = 2


class TrajectorySample(NamedTuple):
    """One sample, in model joint order.

    The three arrays are the sampler's own buffers, overwritten by the next sample():
    copy them to keep them.

    Attributes:
        q_rad, qd_rad_s, qdd_rad_s2: Position rad, velocity rad/s, acceleration rad/s^2.
        phase: See Phase.
        segment: Index of the trajectory point being approached (JTC's end_segment_itr):
            0 before the first point (the approach from the start state), i between points
            i-1 and i, P (the number of points) when finished.
        generation: Which set() call the sample comes from (1 for the first); while a
            replaced trajectory still runs before its successor's start time, its own number.
    """

    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    phase: Phase
    segment: int
    generation: int


def _per_point(field: str, value, n_points: int, n_joints: int) -> np.ndarray | None:
    """A (P, n) float array from an array or per-point sequences; None when no point has any."""
    if value is None:
        return None
    if isinstance(value, np.ndarray) and value.size == 0:
        return None
    rows = list(value) if not isinstance(value, np.ndarray) or value.ndim != 2 else None
    if rows is not None:
        if len(rows) == 0:
            return None
        lengths = [len(r) for r in rows]
        given = [i for i, m in enumerate(lengths) if m > 0]
        if not given:
            return None
        if len(rows) != n_points:
            raise TrajectoryError(f'{field} has {len(rows)} points but time_from_start has {n_points}')
        if len(given) != n_points:
            empty = [i for i, m in enumerate(lengths) if m == 0]
            raise TrajectoryError(
                f'{field} are given on some points and not on points {_few(empty)}: every point '
                'must have the same fields')
        wrong = [i for i, m in enumerate(lengths) if m != n_joints]
        if wrong:
            raise TrajectoryError(
                f'{field} must have {n_joints} values per point (one per joint name), point '
                f'{wrong[0]} has {lengths[wrong[0]]}')
        try:
            arr = np.array(rows, dtype=float)
        except (TypeError, ValueError) as err:
            raise TrajectoryError(f'{field} are not numbers: {err}') from err
    else:
        arr = np.asarray(value, dtype=float)
    if arr.shape != (n_points, n_joints):
        raise TrajectoryError(
            f'{field} must have shape ({n_points}, {n_joints}) (points x joint names), got {arr.shape}')
    bad = ~np.isfinite(arr)
    if bad.any():
        point, col = np.argwhere(bad)[0]
        raise TrajectoryError(f'{field} is not finite at point {point}, column {col}')
    return arr


def _few(indices: Sequence[int], limit: int = 5) -> str:
    shown = ', '.join(str(i) for i in indices[:limit])
    return shown + (f' and {len(indices) - limit} more' if len(indices) > limit else '')


def validate(traj: JointTrajectoryData, joint_names: Sequence[str], now_s: float, *,
             max_points: int = DEFAULT_MAX_POINTS) -> JointTrajectoryData:
    """Check a trajectory as JTC does before accepting it; return it in model joint order.

    Args:
        traj: The received trajectory.
        joint_names: The model's joints, in model order. The trajectory must name each once,
            and no other (JTC's allow_partial_joints_goal is not supported).
        now_s: Time of reception, s, on the clock of the header stamps.
        max_points: Cap on the number of points, so that a huge message is refused before
            set() spends time and memory on it.

    Returns:
        The trajectory with columns in `joint_names` order, float arrays, velocities and
        accelerations None when absent, and start_time_s resolved (0.0 replaced by now_s).

    Raises:
        TrajectoryError: a sentence naming the first problem found.
    """
    model_names = tuple(joint_names)
    try:
        finite_now = math.isfinite(now_s)
    except TypeError:
        finite_now = False
    if not finite_now:
        raise TrajectoryError(f'now_s must be a finite time in s, got {now_s!r}')
    names = tuple(traj.joint_names)
    seen: set[str] = set()
    duplicated = [n for n in names if n in seen or seen.add(n)]
    if duplicated:
        raise TrajectoryError(f'joint names appear twice in the trajectory: {", ".join(duplicated)}')
    unknown = [n for n in names if n not in model_names]
    if unknown:
        raise TrajectoryError(f'the trajectory names joints the model does not have: {", ".join(unknown)} '
                              f'(model joints: {", ".join(model_names)})')
    missing = [n for n in model_names if n not in seen]
    if missing:
        raise TrajectoryError(f'the trajectory lacks model joints {", ".join(missing)}; partial '
                              'joint sets are not supported')

    tfs = np.asarray(traj.time_from_start_s, dtype=float)
    if tfs.ndim != 1:
        raise TrajectoryError(f'time_from_start_s must be one time per point, got shape {tfs.shape}')
    n_points = tfs.shape[0]
    if n_points == 0:
        raise TrajectoryError('the trajectory has no points')
    if n_points > max_points:
        raise TrajectoryError(f'the trajectory has {n_points} points, more than the limit of {max_points}')
    if not np.all(np.isfinite(tfs)):
        i = int(np.flatnonzero(~np.isfinite(tfs))[0])
        raise TrajectoryError(f'time_from_start is not finite at point {i}')
    if tfs[0] < 0.0:
        raise TrajectoryError(f'time_from_start is negative at point 0 ({tfs[0]} s)')
    steps = np.diff(tfs)
    if np.any(steps <= 0.0):
        i = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise TrajectoryError(
            f'time_from_start is not strictly increasing at point {i} ({tfs[i - 1]} s then {tfs[i]} s)')
    start = float(traj.start_time_s)
    if not math.isfinite(start) or start < 0.0:
        raise TrajectoryError(f'start_time_s must be a finite time >= 0 s (0 means now), got {start}')

    n = len(names)
    positions = _per_point('positions', traj.positions, n_points, n)
    if positions is None:
        raise TrajectoryError('the trajectory has no positions: trajectories of velocities or '
                              'accelerations only are not supported')
    velocities = _per_point('velocities', traj.velocities, n_points, n)
    accelerations = _per_point('accelerations', traj.accelerations, n_points, n)
    if accelerations is not None and velocities is None:
        # JTC's interpolation has no branch for this case and commands zeros.
        raise TrajectoryError('the trajectory has accelerations but no velocities; give both or neither')

    if start == 0.0:
        start = float(now_s)
    end = start + float(tfs[-1])
    if end < now_s:
        raise TrajectoryError(
            f'the trajectory ends in the past ({end} s, now is {now_s} s): all its points are late')

    order = np.array([names.index(m) for m in model_names], dtype=int)
    return JointTrajectoryData(
        joint_names=model_names,
        start_time_s=start,
        time_from_start_s=tfs.copy(),
        positions=positions[:, order],
        velocities=None if velocities is None else velocities[:, order],
        accelerations=None if accelerations is None else accelerations[:, order],
    )


@dataclass(frozen=True)
class TrajectoryLimits:
    """What a trajectory must keep to, in model joint order (see check_limits()).

    Attributes:
        lower_rad, upper_rad: Position limits, rad (the URDF's).
        velocity_rad_s: Speed limits, rad/s (the URDF's).
        velocity_margin: How far (a fraction: 0.1 is 10 %) the splines' speed may exceed
            velocity_rad_s before the trajectory is refused.
        position_tolerance_rad: Rounding allowed past a position limit (URDFs give limits
            to 6 decimals of a radian).
    """

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    velocity_margin: float = 0.1
    position_tolerance_rad: float = 1e-6


CHECK_SPACING_S = 0.005
"""check_limits() evaluates each cubic or quintic segment at instants at most this far apart
(s), ends included, at least CHECK_MIN_SAMPLES and at most CHECK_MAX_SAMPLES of them: an
extremum between two samples h apart is underestimated by at most h^2 / 8 times the
largest |derivative| there (3 urad at 1 rad/s^2 for h = 5 ms). Linear segments are exact
at their ends."""
CHECK_MIN_SAMPLES = 8
CHECK_MAX_SAMPLES = 256
CHECK_CHUNK_SAMPLES = 65536
"""Samples (of every joint) evaluated at once: arrays of 65536 x 6 floats (3 MB)."""


APPROACH = 'on the way from the start state to point 0'

STATE_LAGS = 'the measured state lags, not the trajectory'
"""Said of an approach whose gap the joint_states' age explains (start_state_note()); the remedy
then is the joint_states', not the trajectory's (diagnostics.remedy)."""

STATE_LAG_REMEDY = ('fix the joint_states: they come late or have stalled (the driver\'s rate, latency or clock; '
                    '`input freshness` gives their age), or lower joint_state_timeout_s so that the node holds '
                    'instead of starting from a stale state; the trajectory itself may be right')


def start_state_note(joint_names: Sequence[str], start_q_rad: np.ndarray, first_q_rad: np.ndarray,
                     state_age_s: float | None, velocity_rad_s: np.ndarray) -> str:
    """Which one is at fault when the approach from the start state to point 0 is too fast or
    too far: the trajectory, or the measured state it starts from.

    state_age_s is the age (s) of the joint_states the start state is (None: the start state is
    the desired state of the trajectory in force, which the new one should continue). If the
    arm, at its URDF speed limits (rad/s), can have covered the gap on every joint in that
    time, the measured position is where the arm was, not where it is: the joint_states lag.
    Returns '' or '; ...' to append to the finding.
    """
    if state_age_s is None or not math.isfinite(state_age_s):
        return ''
    gap = np.abs(np.asarray(first_q_rad, dtype=float) - np.asarray(start_q_rad, dtype=float))
    j = int(np.argmax(gap / np.asarray(velocity_rad_s, dtype=float)))
    what = f'{joint_names[j]} {gap[j]:.3f} rad'
    age = max(state_age_s, 0.0)
    if np.all(gap <= np.asarray(velocity_rad_s, dtype=float) * age):
        return (f'; {STATE_LAGS}: the start state is the last joint_states, {age:.3f} s old, and the arm at '
                f'its speed limits covers the gap to point 0 ({what}) in that time: it is where the arm was, '
                'not where it is')
    return (f'; the start state is the arm\'s measured position (joint_states {age:.3f} s old, too recent to '
            f'explain the gap): the trajectory\'s point 0 is {what} from where the arm is')


def degrees_hint(value_rad: float, lower_rad: float, upper_rad: float) -> str:
    """' (...degrees...)' when value_rad, read as degrees, lies within the limits (a value in
    degrees given for radians); '' otherwise."""
    as_rad = math.radians(value_rad)
    if abs(value_rad) > 2.0 * math.pi and lower_rad <= as_rad <= upper_rad:  # over a turn: not radians
        return f' (in degrees? {value_rad:g} deg is {as_rad:.4f} rad, within the limits)'
    return ''


def _limit_violation(names: Sequence[str], j: int, value: float, limits: TrajectoryLimits) -> str:
    lo, hi = float(limits.lower_rad[j]), float(limits.upper_rad[j])
    side, limit = ('upper', hi) if value > 0.5 * (lo + hi) else ('lower', lo)
    return f'{names[j]} at {value:.6g} rad is past its {side} limit {limit:+.6f} rad' + degrees_hint(value, lo, hi)


def check_limits(traj: JointTrajectoryData, limits: TrajectoryLimits, *,
                 start_state: np.ndarray | None = None, activation_s: float | None = None,
                 splines: np.ndarray | None = None) -> None:
    """Refuse a trajectory (validated, model order) that leaves the position limits or whose
    splines move faster than the speed limits allow, at its points or between them.

    The splines are those sample() follows (linear, cubic or quintic, so the overshoot of a
    cubic or quintic between two points within the limits counts), evaluated at
    instants CHECK_SPACING_S apart or closer, vectorised over chunks of segments (a 100 000
    point trajectory takes a Python loop of 13 steps, not one per sample).

    Args:
        traj: The output of validate().
        limits: The limits and the speed margin.
        start_state: (3, n) q, qd, qdd the approach to the first point starts from, and
            activation_s (s) when it starts; None: the approach is not checked (not known
            yet). The approach may start outside the limits (a measured state past one): it
            is allowed as far out as it starts.
        splines: (K, 6, n) the coefficients of these splines as _spline_coefficients() gives
            them, the approach's first if it is checked, then each segment's (the plan's:
            TrajectorySampler.prepare() computes them once for both); None: computed here.

    Raises:
        TrajectoryError: naming the joint, the time from the trajectory's start (s), the
            value and the limit of the earliest problem; positions are checked before speeds.
    """
    names = traj.joint_names
    lo = limits.lower_rad - limits.position_tolerance_rad
    hi = limits.upper_rad + limits.position_tolerance_rad
    vmax = limits.velocity_rad_s * (1.0 + limits.velocity_margin)
    q, v, a = traj.positions, traj.velocities, traj.accelerations
    tfs = traj.time_from_start_s
    bad = (q < lo) | (q > hi)
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        raise LimitsError(f'point {i} ({tfs[i]:.6g} s from the start): '
                          + _limit_violation(names, j, float(q[i, j]), limits), traj)
    exps = np.arange(6)
    grids: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def grid(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u (m,) in [0, 1], and d^r/du^r of u^j (m, 6) for r = 0, 1."""
        if m not in grids:
            u = np.linspace(0.0, 1.0, m)
            u_pow = u[:, None] ** exps
            du_pow = np.zeros_like(u_pow)
            du_pow[:, 1:] = u_pow[:, :-1] * exps[1:]
            grids[m] = u, u_pow, du_pow
        return grids[m]

    def parts():
        """(where, coefficients (K, 6, n), durations (K,) s, starts from the start (K,) s,
        lower, upper, speed limits) of the approach, then of chunks of segments, in time order."""
        n = q.shape[1]
        approach = start_state is not None and activation_s is not None and traj.start_time_s + tfs[0] > activation_s
        if approach:
            dur = np.array([traj.start_time_s + tfs[0] - activation_s])
            if splines is not None:
                coef = splines[:1]
            else:
                coef = np.zeros((1, 6, n))
                _spline_coefficients(np.vstack([start_state[0], q[0]]),
                                     None if v is None else np.vstack([start_state[1], v[0]]),
                                     None if a is None else np.vstack([start_state[2], a[0]]), dur, coef)
            yield (APPROACH, coef, dur,
                   np.array([activation_s - traj.start_time_s]),
                   np.minimum(lo, start_state[0]), np.maximum(hi, start_state[0]),
                   np.maximum(vmax, np.abs(start_state[1])), samples(float(dur[0])))
        step = CHECK_CHUNK_SAMPLES // CHECK_MIN_SAMPLES
        for start in range(0, len(tfs) - 1, step):
            stop = min(start + step, len(tfs) - 1)
            m = samples(np.diff(tfs[start:stop + 1]).max())
            for first in range(start, stop, CHECK_CHUNK_SAMPLES // m):  # fewer segments when longer
                last = min(first + CHECK_CHUNK_SAMPLES // m, stop)
                sl = slice(first, last + 1)
                dur = np.diff(tfs[sl])
                if splines is not None:
                    coef = splines[int(approach) + first:int(approach) + last]
                else:
                    coef = np.zeros((last - first, 6, n))
                    _spline_coefficients(q[sl], None if v is None else v[sl], None if a is None else a[sl], dur,
                                         coef)
                yield first, coef, dur, tfs[first:last], lo, hi, vmax, m

    def samples(longest_s: float) -> int:
        if v is None:
            return 2  # linear: extreme at the ends
        return int(min(CHECK_MAX_SAMPLES, max(CHECK_MIN_SAMPLES, math.ceil(longest_s / CHECK_SPACING_S) + 1)))

    with np.errstate(over='ignore', invalid='ignore'):
        try:
            _check_parts(parts(), grid, names, limits)
        except LimitsError as err:
            raise LimitsError(str(err), traj) from None


def _check_parts(parts, grid, names: Sequence[str], limits: TrajectoryLimits) -> None:
    exps = np.arange(6)
    speed_problem = None
    for what, coef, dur, t0, plo, phi, pv, m in parts:
        u, u_pow, du_pow = grid(m)
        if not np.all(np.isfinite(coef)):
            raise TrajectoryError('the trajectory\'s splines are not finite: its positions or velocities '
                                  'are too large for its time steps')
        # q(T u) = sum_j u^j (T^j c_j) and dq/dtau = sum_j j u^(j-1) (T^j c_j) / T: one matrix
        # product (einsum: BLAS threads took 3x longer on a busy machine) over a whole chunk.
        n_seg = dur.shape[0]
        scaled = (coef * dur[:, None, None] ** exps[None, :, None]).transpose(1, 0, 2).reshape(6, -1)
        pos = np.einsum('ij,jk->ik', u_pow, scaled)  # (m, K n) rad, contiguous: reduced over the samples first
        if (pos.min(axis=0) < np.tile(plo, n_seg)).any() or (pos.max(axis=0) > np.tile(phi, n_seg)).any():
            pos = pos.reshape(len(u), n_seg, -1).transpose(1, 0, 2)  # (K, m, n): time order
            k, s, j = (int(x) for x in np.argwhere((pos < plo) | (pos > phi))[0])
            where = what if isinstance(what, str) else f'between points {what + k} and {what + k + 1}'
            out = pos[k, :, j] - 0.5 * (plo[j] + phi[j])
            peak = int(np.argmax(np.abs(out) * (np.sign(out) == np.sign(out[s]))))  # the same side
            value = float(pos[k, peak, j])
            lo_j, hi_j = float(limits.lower_rad[j]), float(limits.upper_rad[j])
            side, limit = ('upper', hi_j) if out[s] > 0 else ('lower', lo_j)
            raise LimitsError(
                f'{where}, the spline of {names[j]} goes past its {side} limit {limit:+.6f} rad '
                f'{t0[k] + dur[k] * u[s]:.6g} s from the start, to {value:.6g} rad at '
                f'{t0[k] + dur[k] * u[peak]:.6g} s' + degrees_hint(value, lo_j, hi_j)
                + ('' if what == APPROACH else ' (a cubic or quintic spline overshoots between points within the limits)'),
                None)
        if speed_problem is None:
            speed = np.abs(np.einsum('ij,jk->ik', du_pow, scaled))  # (m, K n) rad, times the segment's duration
            if (speed.max(axis=0) > np.outer(dur, pv).reshape(-1)).any():
                speed = speed.reshape(len(u), n_seg, -1).transpose(1, 0, 2) / dur[:, None, None]  # rad/s
                k, s, j = (int(x) for x in np.argwhere(speed > pv)[0])
                s = int(np.argmax(speed[k, :, j]))  # the fastest of that segment
                where = what if isinstance(what, str) else f'between points {what + k} and {what + k + 1}'
                speed_problem = (
                    f'{t0[k] + dur[k] * u[s]:.6g} s from the start, {where}: {names[j]} moves at '
                    f'{speed[k, s, j]:.6g} rad/s, over its URDF velocity limit '
                    f'{limits.velocity_rad_s[j]:g} rad/s by more than the margin of '
                    f'{100 * limits.velocity_margin:g} % ({speed[k, s, j] / limits.velocity_rad_s[j]:.3g} times the limit)')
    if speed_problem is not None:
        raise LimitsError(speed_problem, None)


SPLINE_SLICE_SEGMENTS = 4096
"""Segments per slice in _spline_coefficients() and _zeros(): numpy's arithmetic gives the GIL up
only between Python-level steps, and over 10^5 segments at once the quintic's ~40 operations held
it 4-19 ms (the trajectory worker's, while the control loop waited; bench_big_inputs.py, x5)."""


def _zeros(shape: tuple[int, ...]) -> np.ndarray:
    """np.zeros(shape), zero-filled SPLINE_SLICE_SEGMENTS rows at a time: np.zeros of a 99 999-point
    plan's 28.8 MB (calloc from a reused heap: a memset, its pages faulted in) held the GIL 14-18 ms."""
    out = np.empty(shape)
    for lo in range(0, shape[0], SPLINE_SLICE_SEGMENTS):
        out[lo:lo + SPLINE_SLICE_SEGMENTS] = 0.0
    return out


def _spline_coefficients(q: np.ndarray, v: np.ndarray | None, a: np.ndarray | None,
                         durations: np.ndarray, out: np.ndarray) -> None:
    """Write into out (K, 6, n) every segment's polynomial, as JTC's interpolate_between_points.

    q(tau) = sum_j out[k, j] tau^j, rad, with tau in s since the segment start: linear if only
    positions are given, cubic with velocities, quintic with velocities and accelerations.
    Rows a linear or cubic spline does not use are left as they are (zero). In slices of
    SPLINE_SLICE_SEGMENTS segments (element-wise: the same values as in one go).
    """
    for lo in range(0, durations.shape[0], SPLINE_SLICE_SEGMENTS):
        hi = lo + SPLINE_SLICE_SEGMENTS
        _spline_slice(q[lo:hi + 1], None if v is None else v[lo:hi + 1], None if a is None else a[lo:hi + 1],
                      durations[lo:hi], out[lo:hi])


def _spline_slice(q: np.ndarray, v: np.ndarray | None, a: np.ndarray | None,
                  durations: np.ndarray, out: np.ndarray) -> None:
    T1 = durations[:, None]
    T2 = T1 * T1
    T3 = T2 * T1
    qa, qb = q[:-1], q[1:]
    out[:, 0] = qa
    if v is None:
        out[:, 1] = (qb - qa) / T1
    elif a is None:
        va, vb = v[:-1], v[1:]
        out[:, 1] = va
        out[:, 2] = (-3.0 * qa + 3.0 * qb - 2.0 * va * T1 - vb * T1) / T2
        out[:, 3] = (2.0 * qa - 2.0 * qb + va * T1 + vb * T1) / T3
    else:
        va, vb, aa, ab = v[:-1], v[1:], a[:-1], a[1:]
        out[:, 1] = va
        out[:, 2] = 0.5 * aa
        out[:, 3] = (-20.0 * qa + 20.0 * qb - 3.0 * aa * T2 + ab * T2
                     - 12.0 * va * T1 - 8.0 * vb * T1) / (2.0 * T3)
        out[:, 4] = (30.0 * qa - 30.0 * qb + 3.0 * aa * T2 - 2.0 * ab * T2
                     + 16.0 * va * T1 + 14.0 * vb * T1) / (2.0 * T2 * T2)
        out[:, 5] = (-12.0 * qa + 12.0 * qb - aa * T2 + ab * T2
                     - 6.0 * va * T1 - 6.0 * vb * T1) / (2.0 * T2 * T3)


def _fill_powers(flat, tau: float) -> None:
    """Rows of the powers (3, 6), given flat (18,): d^r/dtau^r of tau^j, so that
    powers @ coef = (q, qd, qdd).

    All 18 written by one struct pack into the buffer (an array.array; twelve item stores cost
    half as much again), the constant ones as _new_powers sets them.
    """
    t2 = tau * tau
    t3 = t2 * tau
    _POWERS.pack_into(flat, 0,
                      1.0, tau, t2, t3, t2 * t2, t3 * t2,
                      0.0, 1.0, 2.0 * tau, 3.0 * t2, 4.0 * t3, 5.0 * t2 * t2,
                      0.0, 0.0, 2.0, 6.0 * tau, 12.0 * t2, 20.0 * t3)


_POWERS = struct.Struct('=18d')  # (native doubles: the array.array's)


def _new_powers() -> tuple[array.array, np.ndarray]:
    """The powers' flat buffer and the (3, 6) array over it, constant entries set."""
    flat = array.array('d', bytes(8 * 18))
    flat[0] = 1.0
    flat[7] = 1.0
    flat[14] = 2.0
    return flat, np.frombuffer(flat).reshape(3, 6)


@dataclass
class _Plan:
    """What sample() reads: immutable once built (set() swaps in a new one), except the
    cached segment (`hint` and `cached`).

    Segment k covers [bounds[k], bounds[k + 1]) (the last one to +inf) and is a polynomial
    in tau = t - origins[k]; hold segments ignore tau. Numpy arrays, not lists: a plan of
    100 000 points is built in the worker thread and dropped in the control loop's, where
    freeing 600 000 Python numbers took tens of milliseconds.
    """

    before: np.ndarray  # (3, n) q, 0, 0 returned before bounds[0]
    before_generation: int
    bounds: np.ndarray  # (K + 1,) s, +inf last
    origins: np.ndarray  # (K,) s
    hold: np.ndarray  # (K,) bool
    coef: np.ndarray  # (K, 6, n), see _spline_coefficients
    phases: np.ndarray  # (K,) Phase values
    segments: np.ndarray  # (K,) int
    generations: np.ndarray  # (K,) int
    hint: int = -1
    # Segment `hint` as Python numbers: lower bound, upper bound, hold, origin, phase,
    # segment, generation (numpy scalars cost several times more in the per-cycle sample),
    # and its coefficients' view coef[hint] (an index less a cycle).
    cached: tuple = (math.inf, -math.inf, True, 0.0, Phase.FINISHED, 0, 0, None)

    def segment(self, k: int) -> tuple:
        """Segment k's cached tuple (see `cached`), made the hint."""
        self.hint = k
        self.cached = (float(self.bounds[k]), float(self.bounds[k + 1]), bool(self.hold[k]), float(self.origins[k]),
                       Phase(int(self.phases[k])), int(self.segments[k]), int(self.generations[k]), self.coef[k])
        return self.cached


@dataclass(frozen=True)
class PreparedPlan:
    """A trajectory prepare() validated and turned into splines, for install()."""

    checked: JointTrajectoryData
    plan: _Plan
    base: _Plan | None  # the plan active when it was prepared, which it continues
    generation: int


class TrajectorySampler:
    """The active trajectory of a feedforward node, sampled at the control rate.

    Behaves as joint_trajectory_controller with the spline interpolation:
    - set() makes a trajectory active at max(now, start time). Before its first point it
      moves from the start state (the given current state) to the first point, then
      from point to point (linear, cubic or quintic by the fields given), then holds the last
      position with zero velocity and acceleration.
    - A trajectory with a start time in the future does not cut the running one short: the
      old one runs until the new start time, and the new one starts from the old one's
      desired state at that time (JTC's allow_trajectory_replacement with
      interpolate_from_desired_state: the state measured at handoff is not known here).
      A later set() replaces everything from its own start time on.

    Times are float seconds on one clock; at ROS epoch stamps (about 1.7e9 s) a float
    resolves 0.24 us, which the node may avoid by passing seconds since its own start.

    sample() allocates no arrays: it reuses three output buffers, finds the segment from the
    previous one (or by bisection) and evaluates coefficients computed by set().

    Args:
        joint_names: The model's joints (RobotModel.joint_names): the order of every output.
        max_points: Cap on the points of one trajectory; see validate().
    """

    def __init__(self, joint_names: Sequence[str], *, max_points: int = DEFAULT_MAX_POINTS) -> None:
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.max_points = max_points
        n = len(self.joint_names)
        self._n = n
        self._plan: _Plan | None = None
        self._generation = 0
        self._powers_flat, self._powers = _new_powers()
        self._out = np.zeros((3, n))  # rows q, qd, qdd
        self._q, self._qd, self._qdd = self._out

    @property
    def has_trajectory(self) -> bool:
        """Whether set() has been called: before it, sample() raises."""
        return self._plan is not None

    @property
    def generation(self) -> int:
        """How many trajectories have been made active (TrajectorySample.generation of the last)."""
        return self._generation

    @property
    def end_time_s(self) -> float | None:
        """Time of the last point of the newest trajectory, s (None before any set())."""
        plan = self._plan
        if plan is None:
            return None
        return float(plan.origins[-1])

    def _state(self, current_state) -> np.ndarray:
        n = self._n
        values = (tuple(current_state) + (None, None))[:3]
        out = np.zeros((3, n))
        for i, (label, value) in enumerate(zip(('current position', 'current velocity',
                                                'current acceleration'), values)):
            if value is None:
                if i == 0:
                    raise TrajectoryError('the current state needs a position')
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise TrajectoryError(f'{label} must be {n} finite numbers (one per joint '
                                      f'{", ".join(self.joint_names)}), got {value!r}')
            out[i] = arr
        return out

    def set(self, traj: JointTrajectoryData, now_s: float,
            current_state: tuple[np.ndarray, np.ndarray | None, np.ndarray | None],
            limits: TrajectoryLimits | None = None) -> JointTrajectoryData:
        """Validate a trajectory and make it the active one: install(prepare(...)).

        Args:
            traj: The received trajectory (any joint order).
            now_s: Time of reception, s, on the clock of the header stamps.
            current_state: (q rad, qd rad/s, qdd rad/s^2) at now_s in model order; qd and
                qdd may be None (zero). The start state when the trajectory starts now; when
                it starts later and nothing runs, its position is held until then; when it
                starts later and another trajectory runs, it is not used.
            limits: Position and speed limits its points and splines (the approach from
                the start state included) must keep (see check_limits()); None: not checked.

        Returns:
            The validated trajectory in model joint order (see validate()).

        Raises:
            TrajectoryError: the trajectory or the current state is not acceptable; the
                active trajectory is then left unchanged, as JTC rejects a goal.
        """
        prepared = self.prepare(traj, now_s, current_state, limits)
        self.install(prepared)
        return prepared.checked

    def prepare(self, traj: JointTrajectoryData, now_s: float,
                current_state: tuple[np.ndarray, np.ndarray | None, np.ndarray | None],
                limits: TrajectoryLimits | None = None) -> PreparedPlan:
        """What set() computes (validation and splines, the costly part: ~1.3 ms per 1000
        points), without making it active: safe in another thread than sample()'s, which it
        does not disturb. install() makes it active. Arguments and errors as set()'s."""
        checked = validate(traj, self.joint_names, now_s, max_points=self.max_points)
        state = self._state(current_state)
        now = float(now_s)
        activation = max(now, checked.start_time_s)
        generation = self._generation + 1
        old = self._plan

        if activation > now and old is not None:
            # Deferred: the old plan runs until the new start, from its segment holding now;
            # a segment of it starting exactly at the new start is replaced, not kept.
            first = max(0, int(np.searchsorted(old.bounds, now, side='right')) - 1)
            last = max(first, int(np.searchsorted(old.bounds, activation, side='left')))
            # Fresh scratch arrays: prepare() may run in another thread than sample().
            start_state = _evaluate(old, activation, np.zeros((3, self._n)))
            before, before_generation, kept = old.before, old.before_generation, (old, first, last)
        elif activation > now:
            # Nothing runs: hold the current position until the start time.
            start_state = before = _held(state[0])
            before_generation, kept = generation, None
        else:
            start_state, before, before_generation, kept = state, _held(state[0]), generation, None
        with np.errstate(over='ignore', invalid='ignore'):  # (splines too large to be finite: refused below)
            new, splines = self._new_plan(checked, activation, start_state, generation, before, before_generation,
                                          kept=kept)
        if limits is not None:
            # The plan's splines, checked: computed once (twice, they cost ~0.3 ms of a 501-point seam's preview).
            check_limits(checked, limits, start_state=start_state, activation_s=activation, splines=splines)
        if not np.all(np.isfinite(new.coef)):
            raise TrajectoryError('the trajectory\'s splines are not finite: its positions or velocities '
                                  'are too large for its time steps')
        return PreparedPlan(checked, new, old, generation)

    def install(self, prepared: PreparedPlan) -> None:
        """Make a prepared trajectory the active one.

        Raises:
            TrajectoryError: another trajectory was made active since prepare() (the
                prepared one was built on what that replaced).
        """
        if prepared.base is not self._plan or prepared.generation != self._generation + 1:
            raise TrajectoryError('the trajectory in force changed while this one was prepared (another '
                                  'was made active, or the clock jumped back and dropped it)')
        self._plan = prepared.plan  # one assignment: sample() in another thread sees the old or the new plan
        self._generation = prepared.generation

    def _new_plan(self, checked: JointTrajectoryData, activation: float, start_state: np.ndarray,
                  generation: int, before: np.ndarray, before_generation: int,
                  kept: tuple[_Plan, int, int] | None = None) -> tuple[_Plan, np.ndarray]:
        """The plan: kept segments [first, last) of an old plan, then the new trajectory's; and
        the new trajectory's splines (K, 6, n), the approach's first if any, dropped ones
        included (check_limits' `splines`)."""
        times = checked.start_time_s + checked.time_from_start_s  # absolute point times, s
        q, v, a = checked.positions, checked.velocities, checked.accelerations
        n_points = times.shape[0]
        approach = bool(times[0] > activation)
        origins = np.concatenate([[activation], times]) if approach else times.copy()
        segments = np.arange(0 if approach else 1, n_points + 1)
        # A start in the past (JTC samples such a trajectory where it is now): drop the
        # segments over before activation, keep the one holding it.
        drop = max(0, int(np.searchsorted(origins, activation, side='right')) - 1)
        n_old = 0 if kept is None else kept[2] - kept[1]
        n_new = len(origins) - drop
        coef = _zeros((n_old + n_new + drop, 6, self._n))  # dropped rows are computed, then cut
        if kept is not None:
            old, first, last = kept
            coef[:n_old] = old.coef[first:last]
        mine = coef[n_old:]
        if approach:
            # From the start state to the first point, with the first point's fields.
            _spline_coefficients(np.vstack([start_state[0], q[0]]),
                                 None if v is None else np.vstack([start_state[1], v[0]]),
                                 None if a is None else np.vstack([start_state[2], a[0]]),
                                 np.array([times[0] - activation]), mine[:1])
        if n_points > 1:
            # (durations from time_from_start: differences of absolute times near 1.7e9 s lose
            # 2e-7 s to rounding, which bends a 10 ms quintic into a torque blip)
            _spline_coefficients(q, v, a, np.diff(checked.time_from_start_s), mine[int(approach):-1])
        mine[-1, 0] = q[-1]  # the hold after the last point
        splines = mine[:-1]
        if drop:
            coef = np.concatenate([coef[:n_old], mine[drop:]])
        hold = np.zeros(len(origins), dtype=bool)
        hold[-1] = True
        phases = np.full(len(origins), int(Phase.ACTIVE), dtype=np.int8)
        phases[-1] = int(Phase.FINISHED)
        generations = np.full(n_new, generation, dtype=np.int64)
        bounds = np.maximum(origins[drop:], activation)
        origins, hold, phases, segments = origins[drop:], hold[drop:], phases[drop:], segments[drop:]
        if kept is not None:
            sl = slice(first, last)
            bounds = np.concatenate([old.bounds[sl], bounds])
            origins = np.concatenate([old.origins[sl], origins])
            hold = np.concatenate([old.hold[sl], hold])
            phases = np.concatenate([old.phases[sl], phases])
            segments = np.concatenate([old.segments[sl], segments])
            generations = np.concatenate([old.generations[sl], generations])
        bounds = np.append(bounds, math.inf)  # sentinel: the last segment never ends
        return _Plan(before=before, before_generation=before_generation, bounds=bounds,
                     origins=origins, hold=hold, coef=coef, phases=phases, segments=segments,
                     generations=generations), splines

    def sample(self, t_s: float, out: np.ndarray | None = None) -> TrajectorySample:
        """The desired state at t_s (s, the clock of set()'s now_s), in model joint order.

        out: a (3, n) float64 array the sample is written into (rows q, qd, qdd), the arrays
        returned being its rows; None: the sampler's own buffers (see TrajectorySample).

        Depends only on t_s and the set() calls so far, not on earlier samples (the cached
        segment index only speeds the search up). Times before the latest set()'s now_s
        are not meant to be sampled: they answer from what that set() kept.

        Raises:
            TrajectoryError: no trajectory has been set, or t_s is not finite.
        """
        plan = self._plan
        if plan is None:
            raise TrajectoryError('no trajectory has been set')
        if not math.isfinite(t_s):
            raise TrajectoryError(f'sample time must be finite, got {t_s!r}')
        lo, hi, hold, origin, phase, segment, generation, coef = plan.cached
        # Control loops sample forward: try the cached segment and its successor first.
        if not (lo <= t_s < hi):
            bounds = plan.bounds
            k = plan.hint + 1
            if not (0 < k < len(bounds) - 1 and bounds[k] <= t_s < bounds[k + 1]):
                k = int(np.searchsorted(bounds, t_s, side='right')) - 1
                if k < 0:
                    if out is None:
                        self._out[:] = plan.before
                        return TrajectorySample(self._q, self._qd, self._qdd, Phase.BEFORE_START,
                                                0, plan.before_generation)
                    out[:] = plan.before
                    return TrajectorySample(out[0], out[1], out[2], Phase.BEFORE_START, 0, plan.before_generation)
            lo, hi, hold, origin, phase, segment, generation, coef = plan.segment(k)
        _fill_powers(self._powers_flat, 0.0 if hold else t_s - origin)
        # (np.dot, not np.matmul: the same BLAS product, but matmul's gufunc machinery, an
        # NpyIter each call, cost more in the cycle than dot's Python dispatcher, perf-sampled.)
        if out is None:
            np.dot(self._powers, coef, out=self._out)
            return TrajectorySample(self._q, self._qd, self._qdd, phase, segment, generation)
        np.dot(self._powers, coef, out=out)
        return TrajectorySample(out[0], out[1], out[2], phase, segment, generation)

    def sample_many(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample at each of times_s (s): (T, n) arrays of q, qd, qdd, each row what sample()
        returns at that time, bit for bit (see sample_block)."""
        block = self.sample_block(times_s)
        return block.q_rad, block.qd_rad_s, block.qdd_rad_s2

    def sample_block(self, times_s: np.ndarray) -> SampledBlock:
        """sample() at each of times_s (finite, s) at once, bit for bit: see sample_plan()."""
        if self._plan is None:
            raise TrajectoryError('no trajectory has been set')
        return sample_plan(self._plan, times_s)


class SampledBlock(NamedTuple):
    """TrajectorySample for many times: phase, segment, generation (T,) and q, qd, qdd (T, n)
    in rad, rad/s, rad/s^2."""

    phase: np.ndarray
    segment: np.ndarray
    generation: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray


def sample_plan(plan: _Plan, times_s: np.ndarray) -> SampledBlock:
    """What TrajectorySampler.sample() returns at each of times_s (finite, s), bit for bit,
    for a plan (installed, or prepared and not yet: PreparedPlan.plan).

    The segment search is searchsorted (bisect_right) on the plan's bounds; the powers are
    _fill_powers' element-wise products; each (3, 6) @ (6, n) product is the same BLAS call
    sample()'s np.dot makes, through a stacked matmul.
    """
    times = np.asarray(times_s, dtype=float).reshape(-1)
    k = np.searchsorted(plan.bounds, times, side='right') - 1
    before = k < 0
    kk = np.where(before, 0, k)
    tau = np.where(plan.hold[kk], 0.0, times - plan.origins[kk])
    t2 = tau * tau
    t3 = t2 * tau
    powers = np.zeros((len(times), 3, 6))
    powers[:, 0, 0] = 1.0
    powers[:, 1, 1] = 1.0
    powers[:, 2, 2] = 2.0
    powers[:, 0, 1] = tau
    powers[:, 0, 2] = t2
    powers[:, 0, 3] = t3
    powers[:, 0, 4] = t2 * t2
    powers[:, 0, 5] = t3 * t2
    powers[:, 1, 2] = 2.0 * tau
    powers[:, 1, 3] = 3.0 * t2
    powers[:, 1, 4] = 4.0 * t3
    powers[:, 1, 5] = 5.0 * t2 * t2
    powers[:, 2, 3] = 6.0 * tau
    powers[:, 2, 4] = 12.0 * t2
    powers[:, 2, 5] = 20.0 * t3
    out = np.matmul(powers, plan.coef[kk])
    phase = plan.phases[kk].astype(np.int64)
    segment = plan.segments[kk].astype(np.int64)
    generation = plan.generations[kk].astype(np.int64)
    if before.any():
        out[before] = plan.before
        phase[before] = int(Phase.BEFORE_START)
        segment[before] = 0
        generation[before] = plan.before_generation
    return SampledBlock(phase, segment, generation, out[:, 0, :], out[:, 1, :], out[:, 2, :])


def _evaluate(plan: _Plan, t: float, out: np.ndarray) -> np.ndarray:
    """sample() without the cached segment, into out (3, n)."""
    k = int(np.searchsorted(plan.bounds, t, side='right')) - 1
    if k < 0:
        out[:] = plan.before
        return out
    flat, powers = _new_powers()  # (fresh: prepare() may run in another thread than sample())
    _fill_powers(flat, 0.0 if plan.hold[k] else t - float(plan.origins[k]))
    np.dot(powers, plan.coef[k], out=out)
    return out


def _held(q: np.ndarray) -> np.ndarray:
    """A state (3, n) holding q (rad) with zero velocity and acceleration."""
    out = np.zeros((3, q.shape[0]))
    out[0] = q
    return out
