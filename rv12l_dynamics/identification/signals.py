"""From joint_states messages to identification samples: checked, split at gaps, resampled,
zero-phase filtered and differentiated.

The JointState message has no acceleration, and a drive's velocity is often a coarse
difference: velocity and acceleration are the first and second derivatives (central
differences) of the position after a zero-phase Butterworth low-pass (scipy.signal.sosfiltfilt).
The effort is kept as measured (resampled only): its white noise does not bias a least-squares
fit, while a low-pass on it would smooth the step the Coulomb friction makes at each velocity
reversal, which the model of the filtered motion keeps sharp (filtering both sides is right
only for a model linear in the motion). Each stretch without a gap is filtered on its own,
and its ends, where the filter has no data on one side, are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rv12l_dynamics.errors import InputError


class IdentificationInputError(InputError):
    """Data that cannot be identified from: no efforts, wrong lengths, too little of it."""


DEFAULT_CUTOFF_HZ = 5.0
"""Low-pass cutoff of positions and efforts, Hz: above an excitation's harmonics, below the
noise that differentiating twice amplifies."""

GAP_FACTOR = 5.0
"""A stamp step over this many times the median step is a gap."""


@dataclass
class JointStateSeries:
    """joint_states of one bag as arrays, in model joint order.

    Attributes:
        source: What they were read from (the bag path), for messages.
        stamp_s: Header stamps, s, shape (N,). position_rad, effort_nm: (N, nq).
    """

    source: str
    stamp_s: np.ndarray
    position_rad: np.ndarray
    effort_nm: np.ndarray


@dataclass
class Samples:
    """Identification samples: time (s), q (rad), qd (rad/s), qdd (rad/s^2), tau (N m), (N, nq)."""

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_s)

    @staticmethod
    def join(parts: list[Samples]) -> Samples:
        if not parts:
            raise IdentificationInputError('no samples')
        return Samples(*(np.concatenate([getattr(p, k) for p in parts]) for k in ('t_s', 'q', 'qd', 'qdd', 'tau')),
                       warnings=[w for p in parts for w in p.warnings])


def clean_stamps(series: JointStateSeries) -> tuple[JointStateSeries, list[str]]:
    """Drop messages whose stamp does not advance (a driver republishing a stale state, or
    stamps out of order): one warning line saying how many."""
    t = series.stamp_s
    if len(t) and not np.any(t > 0):
        raise IdentificationInputError(f'{series.source}: every joint_states header stamp is zero: the '
                                       'driver does not stamp its states; they cannot be differentiated')
    keep = np.ones(len(t), dtype=bool)
    latest = -np.inf
    for i, ti in enumerate(t):
        if ti <= latest:
            keep[i] = False
        else:
            latest = ti
    warnings = []
    dropped = int(np.count_nonzero(~keep))
    if dropped:
        first = int(np.flatnonzero(~keep)[0])
        warnings.append(f'{series.source}: {dropped} of {len(t)} joint_states have a stale stamp (not after the '
                        f'one before, first at t0+{t[first] - t[0]:.3f} s): dropped')
        if dropped > len(t) // 2:
            raise IdentificationInputError(f'{series.source}: {dropped} of {len(t)} joint_states have stale '
                                           'stamps (repeated or going back): the stamps do not time the '
                                           'measurements')
    return JointStateSeries(series.source, t[keep], series.position_rad[keep], series.effort_nm[keep]), warnings


def segments(stamp_s: np.ndarray, source: str = '') -> tuple[list[slice], float, list[str]]:
    """The stretches between gaps (slices), the median stamp step (s), a warning for the gaps."""
    if len(stamp_s) < 3:
        raise IdentificationInputError(f'{source}: {len(stamp_s)} joint_states: too few to identify from')
    dt = np.diff(stamp_s)
    step = float(np.median(dt))
    cuts = np.flatnonzero(dt > GAP_FACTOR * step)
    bounds = [0, *(cuts + 1).tolist(), len(stamp_s)]
    warnings = []
    if len(cuts):
        longest = int(cuts[np.argmax(dt[cuts])])
        warnings.append(f'{source}: {len(cuts)} gap(s) in joint_states (longest {dt[longest]:.3f} s at '
                        f't0+{stamp_s[longest] - stamp_s[0]:.3f} s, median step {step * 1e3:.2f} ms): '
                        f'each stretch between gaps is filtered on its own')
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])], step, warnings


def estimate(series: JointStateSeries, cutoff_hz: float = DEFAULT_CUTOFF_HZ, rate_hz: float | None = None) -> Samples:
    """Samples of a series (module docstring): stale stamps dropped, split at gaps, each stretch
    resampled at its median step, filtered at cutoff_hz, differentiated, trimmed at its ends
    by one filter period, and kept at about rate_hz (default: 20 times the cutoff)."""
    from scipy.signal import butter, sosfiltfilt

    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise IdentificationInputError(f'the filter cutoff must be a positive number of Hz, got {cutoff_hz!r}')
    series, warnings = clean_stamps(series)
    parts, step, more = segments(series.stamp_s, series.source)
    warnings += more
    fs = 1.0 / step
    if cutoff_hz >= 0.45 * fs:
        raise IdentificationInputError(f'{series.source}: filter cutoff {cutoff_hz:g} Hz is too close to half '
                                       f'the joint_states rate ({fs:.1f} Hz)')
    sos = butter(4, cutoff_hz / (0.5 * fs), output='sos')
    trim = int(np.ceil(fs / cutoff_hz))
    keep_every = max(1, int(fs / (rate_hz or 20.0 * cutoff_hz)))
    out, short = [], 0
    for part in parts:
        t = series.stamp_s[part]
        if len(t) < 6 * trim + 20:
            short += len(t)
            continue
        grid = t[0] + step * np.arange(int(np.floor((t[-1] - t[0]) / step)) + 1)
        q = np.column_stack([np.interp(grid, t, c) for c in series.position_rad[part].T])
        tau = np.column_stack([np.interp(grid, t, c) for c in series.effort_nm[part].T])
        qf = sosfiltfilt(sos, q, axis=0)
        qd = np.gradient(qf, step, axis=0)
        qdd = np.gradient(qd, step, axis=0)
        sel = slice(trim, len(grid) - trim, keep_every)
        out.append(Samples(grid[sel], qf[sel], qd[sel], qdd[sel], tau[sel]))
    if short:
        warnings.append(f'{series.source}: {short} joint_states in stretches shorter than '
                        f'{(6 * trim + 20) * step:.2f} s between gaps: not used')
    if not out:
        raise IdentificationInputError(f'{series.source}: no stretch of joint_states without a gap is long '
                                       f'enough ({(6 * trim + 20) * step:.2f} s at least)')
    samples = Samples.join(out)
    samples.warnings = warnings
    return samples
