"""Contact detection by the torque residual (issue 17): latency and estimated wrench.

A synthetic motion of every joint (multi-sine, 1 kHz), drive efforts from the model with a
step force on the tool from t = 1 s and Gaussian effort noise; the node's observer and contact
check (engine/residual.py, default gain and hold) at thresholds set so that the settled
residual of the most loaded joint is `ratio` times its threshold. Prints, per ratio: the
detection latency after the force, the time the residual took to cross (latency minus the
hold), the force estimated at the contact's peak against the applied one, and any alarm before
the contact. Also the same with the node's model differing from the robot's (payload +20 %).

Then the false alarms the default thresholds (15 % of the effort limits) give over motion
with no contact at all, efforts from a robot whose payload is 20 % heavier than the node's
model (as a torch change, or the spread an identified model leaves) plus the noise: a
10-minute random motion at 500 Hz, and the joint_states of every shipped bag (efforts
computed along them, accelerations by differentiation).

    .venv/bin/python bench/bench_contact.py [--noise NM] [--seeds N] [--minutes MIN]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from pathlib import Path

from rv12l_dynamics.engine import residual as rs
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import Payload


def motion(duration_s: float, seed: int, rate_hz: float = 1000.0):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    q0 = np.array([0.1, -0.3, 0.4, 0.2, 0.6, -0.2])
    amp, w, ph = rng.uniform(0.1, 0.3, (3, 6)), rng.uniform(0.5, 2.0, (3, 6)), rng.uniform(0, 2 * np.pi, (3, 6))
    arg = w[None] * t[:, None, None] + ph[None]
    return (t, q0 + (amp * np.sin(arg)).sum(axis=1), (amp * w * np.cos(arg)).sum(axis=1),
            (-amp * w ** 2 * np.sin(arg)).sum(axis=1))


def efforts(robot, t, q, qd, qdd, force, t_contact):
    dyn = InverseDynamics(robot)
    w = np.array([*force, 0.0, 0.0, 0.0])
    return np.array([dyn.torque(q[k], qd[k], qdd[k], w if t[k] >= t_contact else None, WrenchFrame.BASE)
                     for k in range(len(t))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--noise', type=float, default=1.0, help='effort noise, N m (standard deviation)')
    ap.add_argument('--seeds', type=int, default=3, help='motions per case')
    ap.add_argument('--minutes', type=float, default=10.0, help='length of the random motion, min')
    args = ap.parse_args()
    nominal = RobotModel.default()
    heavier = nominal.with_payload(Payload(mass_kg=14.4, com_m=(0.0, 0.01, 0.11), inertia_kgm2=(0.07, 0.07, 0.035)))
    force = np.array([0.0, 0.0, -500.0])
    print(f'load {os.getloadavg()[0]:.2f}; gain K {rs.DEFAULT_GAIN_PER_S:g}/s, hold {rs.DEFAULT_HOLD_S * 1e3:g} ms, '
          f'effort noise {args.noise:g} N m, force {np.linalg.norm(force):g} N down on the tool at t = 1 s')
    print(f'{"robot":<16}{"ratio":>6}{"latency ms":>22}{"force est. N (z)":>24}{"error %":>9}{"early":>7}')
    for label, robot in (('same model', nominal), ('payload +20 %', heavier)):
        for ratio in (1.5, 2.0, 3.0, 5.0, 10.0):
            lat, est, early = [], [], 0
            for seed in range(args.seeds):
                t, q, qd, qdd = motion(2.0, seed)
                tau = efforts(robot, t, q, qd, qdd, force, 1.0) + np.random.default_rng(seed).normal(0, args.noise, q.shape)
                obs = rs.MomentumObserver(nominal).observe(rs.ObserverState(), t, q, qd, tau)
                settled = np.abs(obs.r_nm[np.searchsorted(t, 1.3)])
                # threshold so that the most loaded joint settles at `ratio` thresholds; other
                # joints at their share, never below 5 x the noise
                thr = np.maximum(settled.max() / ratio * settled / settled.max(), 5.0 * args.noise)
                thr[np.argmax(settled)] = settled.max() / ratio
                started, _, _ = rs.ContactCheck(nominal, thr).check(rs.ContactState(), obs, q)
                early += sum(1 for c in started if c.onset_s < 1.0)
                late = [c for c in started if c.onset_s >= 1.0]
                if late:
                    lat.append((late[0].detected_s - 1.0) * 1e3)
                    k = np.searchsorted(t, 1.3)
                    est.append(rs.ContactCheck(nominal, thr).explain(q[k], obs.r_nm[k])[0][2])
            lat_s = f'{min(lat):.1f}-{max(lat):.1f}' if lat else 'missed'
            est_s = f'{min(est):.0f} to {max(est):.0f}' if est else '-'
            err = f'{100 * max(abs(e - force[2]) for e in est) / abs(force[2]):.1f}' if est else '-'
            print(f'{label:<16}{ratio:>6g}{lat_s:>22}{est_s:>24}{err:>9}{early:>7}')
    false_alarms(nominal, heavier, args)


def random_motion(robot, minutes: float, rate_hz: float, seed: int = 11):
    """A smooth random motion over much of each joint's range: sums of sines, 0.05-0.5 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, minutes * 60.0, 1.0 / rate_hz)
    lim = robot.limits
    mid = 0.5 * (lim.lower_rad + lim.upper_rad)
    half = 0.5 * (lim.upper_rad - lim.lower_rad)
    mid[2] -= 0.3 * half[2]  # (keep the elbow out of the stretched-out singularity)
    f = rng.uniform(0.05, 0.5, (4, 6))
    amp = rng.uniform(0.05, 0.1, (4, 6)) * np.minimum(half, 2.0)
    ph = rng.uniform(0, 2 * np.pi, (4, 6))
    w = 2 * np.pi * f
    q = np.empty((len(t), 6))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for a in range(0, len(t), 60000):  # in blocks: 4 x 6 x 300 000 doubles at once is a lot
        arg = w[None] * t[a:a + 60000, None, None] + ph[None]
        q[a:a + 60000] = mid + (amp * np.sin(arg)).sum(axis=1)
        qd[a:a + 60000] = (amp * w * np.cos(arg)).sum(axis=1)
        qdd[a:a + 60000] = (-amp * w ** 2 * np.sin(arg)).sum(axis=1)
    speed = np.abs(qd).max(axis=0) / lim.velocity_rad_s
    return t, q, qd, qdd, speed


def _supervise(model, t, q, qd, tau):
    sup = rs.ContactSupervisor(model)
    for a in range(0, len(t), 5000):  # blocks, as replay feeds it
        sup.update(t[a:a + 5000], q[a:a + 5000], qd[a:a + 5000], tau[a:a + 5000])
    return sup


def false_alarms(nominal, heavier, args) -> None:
    import time

    print(f'\nno contact, efforts from a payload 20 % heavier than the model, noise {args.noise:g} N m; '
          f'thresholds {rs.DEFAULT_THRESHOLD_FRACTION:.0%} of the effort limits')
    print(f'{"motion":<34}{"samples":>9}{"alarms":>8}{"peak |r|/threshold":>20}{"us/sample":>11}')
    rng = np.random.default_rng(5)
    t, q, qd, qdd, speed = random_motion(heavier, args.minutes, 500.0)
    tau = InverseDynamics(heavier).torque_batch(q, qd, qdd) + rng.normal(0, args.noise, q.shape)
    t0 = time.perf_counter()
    sup = _supervise(nominal, t, q, qd, tau)
    us = (time.perf_counter() - t0) / len(t) * 1e6
    r_share = sup.peak_share
    print(f'{f"random {args.minutes:g} min (peak speed {speed.max():.0%})":<34}{len(t):>9}'
          f'{sup.contact_state.count:>8}{r_share:>20.2f}{us:>11.1f}')
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    root = Path(__file__).resolve().parents[1] / 'bags'
    for bag in sorted(p for p in root.iterdir() if (p / 'metadata.yaml').is_file()):
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            conns = [c for c in reader.connections if c.topic == '/joint_states']
            rows = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position, m.velocity)
                    for c, _, raw in reader.messages(connections=conns)
                    for m in [reader.deserialize(raw, c.msgtype)]]
        ts = np.array([r[0] for r in rows])
        qs = np.array([r[1] for r in rows])
        qds = np.array([r[2] for r in rows]) if len(rows[0][2]) else np.gradient(qs, ts, axis=0)
        qdds = np.gradient(qds, ts, axis=0)
        tau = InverseDynamics(heavier).torque_batch(qs, qds, qdds) + rng.normal(0, args.noise, qs.shape)
        sup = _supervise(nominal, ts, qs, qds, tau)
        print(f'{"bags/" + bag.name:<34}{len(ts):>9}{sup.contact_state.count:>8}{sup.peak_share:>20.2f}{"":>11}')


if __name__ == '__main__':
    main()
