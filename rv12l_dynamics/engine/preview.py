"""A trajectory evaluated whole when it comes, before it moves: the node's preview.

The paper's lesson is to simulate the seam first. When a trajectory is accepted its plan
is evaluated at the control rate from its activation to its last point, on the batched
engine (evaluation.Engine), with the jump detector's state as the node's detector left it:
the events the cycles would find, and the torques they would command, are known before the
first cycle samples it. The node publishes the result as its `trajectory preview` status;
with preview.on_jump "reject" a predicted ERROR refuses the trajectory; and the control
cycle then serves the evaluated events instead of running the detector (pipeline.py).
Live checks that only measured inputs can trigger (a joint_states jump, staleness, a
wrench) stay in the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine.evaluation import Engine, Evaluation, control_times
from rv12l_dynamics.engine.jumps import Severity

if TYPE_CHECKING:
    from rv12l_dynamics.engine.jumps import DetectorState, StepClass
    from rv12l_dynamics.engine.trajectory import PreparedPlan

PREVIEW_CHECK = 'trajectory preview'
"""The status's check name: '<node>: trajectory preview'."""

MAX_LISTED_EVENTS = 20
"""Events listed one by one in the status's KeyValues (the count is always there)."""


@dataclass(frozen=True)
class Preview:
    """A trajectory's evaluation at the control rate, before its start.

    Attributes:
        evaluation: The rows from activation to the last point (see evaluation.Evaluation).
        origin_s: The trajectory's start (header stamp), s: events' t_from_start_s count from it.
        activation_s: When it takes effect, s.
        rate_hz: The control rate it was evaluated at.
        level: The worst predicted event's severity (diagnostics OK, WARN or ERROR).
        elapsed_s: The evaluation's CPU wall time (perf_counter), s.
        effort_limits_nm: (n,) the limits the peak torques are shared against.
    """

    evaluation: Evaluation
    origin_s: float
    activation_s: float
    rate_hz: float
    level: int
    elapsed_s: float
    effort_limits_nm: np.ndarray

    @property
    def first_error(self):
        """The first predicted ERROR event, or None."""
        return next((e for e in self.evaluation.events if e.severity >= Severity.ERROR), None)

    def refusal(self) -> str:
        """Why preview.on_jump "reject" refuses it (one line)."""
        e = self.first_error
        return (f'the preview predicts {e.kind.value} (ERROR) at {e.t_s - self.origin_s:.3f} s from its start: '
                f'{e.cause}. What to do: {diagnostics.remedy(e)} (preview.on_jump is "reject": the '
                'trajectory in force goes on)')

    def peak_share(self) -> np.ndarray:
        """(n,) per joint the largest demanded torque over its effort limit (1 = at the limit)."""
        tau = self.evaluation.tau_rnea_nm
        finite = np.where(np.isfinite(tau), np.abs(tau), np.inf)
        return finite.max(axis=0) / self.effort_limits_nm if len(tau) else np.zeros_like(self.effort_limits_nm)

    def status(self, node_name: str, joint_names, hardware_id: str = '') -> diagnostics.Status:
        """The `trajectory preview` status: level the worst predicted event; message the count
        and the first of the worst; KeyValues per event (time from start, joint, kind,
        magnitude, threshold, severity) and the peak torque share of each joint's limit."""
        ev = self.evaluation
        events = ev.events
        share = self.peak_share()
        duration = float(ev.t_s[-1] - self.activation_s) if len(ev) else 0.0
        values = [('events', str(len(events))), ('samples', str(len(ev))), ('rate_hz', f'{self.rate_hz:g}'),
                  ('duration_s', f'{duration:.6g}'), ('start_in_s', f'{self.activation_s - self.origin_s:.6g}'),
                  ('evaluated_in_s', f'{self.elapsed_s:.6f}')]
        for i, e in enumerate(events[:MAX_LISTED_EVENTS]):
            values += [(f'event.{i}.t_from_start_s', f'{e.t_s - self.origin_s:.6f}'),
                       (f'event.{i}.joint', e.joint or ','.join(e.joints) or 'arm'),
                       (f'event.{i}.kind', e.kind.value), (f'event.{i}.severity', e.severity.name),
                       (f'event.{i}.magnitude', f'{e.magnitude:.6g}'), (f'event.{i}.threshold', f'{e.threshold:.6g}'),
                       (f'event.{i}.unit', e.unit)]
        values += [(f'peak_torque_share.{j}', f'{s:.4f}') for j, s in zip(joint_names, share.tolist())]
        worst = max(share.tolist(), default=0.0)
        if not events:
            message = (f'no jump predicted over {duration:.3f} s at {self.rate_hz:g} Hz; peak torque '
                       f'{100 * worst:.0f} % of its limit')
        else:
            top = max(events, key=lambda e: e.severity)
            message = (f'{len(events)} event(s) predicted over {duration:.3f} s; first {top.severity.name}: '
                       f'{top.kind.value} at {top.t_s - self.origin_s:.3f} s from the start: {top.cause}')
        return diagnostics.Status(self.level, f'{node_name}: {PREVIEW_CHECK}', message, hardware_id, values)


def preview_plan(engine: Engine, prepared: PreparedPlan, steps: dict[int, StepClass], activation_s: float,
                 rate_hz: float, state: DetectorState | None, effort_limits_nm: np.ndarray) -> Preview:
    """Evaluate a prepared trajectory from activation_s to its last point at rate_hz; the
    detector starts from `state` (taken over; None: fresh)."""
    start = time.perf_counter()
    checked = prepared.checked
    origin = checked.start_time_s
    end = origin + float(checked.time_from_start_s[-1])
    times = control_times(activation_s, max(end, activation_s), rate_hz)
    ev = engine.evaluate_plan(prepared.plan, times, steps, prepared.generation, origin, state, snapshots=True)
    level = max((int(e.severity) for e in ev.events), default=diagnostics.OK)
    return Preview(ev, origin, activation_s, rate_hz, level, time.perf_counter() - start,
                   np.asarray(effort_limits_nm, dtype=float).copy())
