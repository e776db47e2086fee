"""The singularity measures of the jump detector for many samples at once, as intervals that
hold them. Only to decide where the exact per-sample measures (JumpDetector, Pinocchio) must
run: an interval within SING_MARGIN of a threshold sends its sample to the exact check.

Two levels. The first takes the measures every ANCHOR_ROWS-th sample (a numpy forward
kinematics, and the Jacobian's singular values) and bounds the samples in between by how far
the joints moved from the anchors either side: each measure, and the Jacobian, is Lipschitz
in q with constants read from the chain's geometry (SingularityScreen.lipschitz). Where such
a bound reaches a threshold, the second takes the measures of every sample of that run (the
forward kinematics of each, and an interval holding each Jacobian's inverse condition number).
"""

from __future__ import annotations

import math

import numpy as np

SVD_ANCHOR = 32
"""The singularity screen computes the Jacobian's singular values every SVD_ANCHOR-th sample
and bounds them in between."""

SVD_SUB = 8
"""... and every SVD_SUB-th sample of an SVD_ANCHOR run where a bound reaches a threshold
(SVD_ANCHOR a multiple of it)."""

SING_MARGIN = 1e-6
"""Margin (rad, m, or 1 for the inverse condition number) around the singularity thresholds
within which the approximate measures send a sample to the exact detector. The numpy
forward kinematics agrees with Pinocchio's to ~1e-14."""

ANCHOR_ROWS = 32
"""The first level takes the measures every ANCHOR_ROWS-th sample (and the last), and bounds
the samples in between from the anchors either side (at 1 kHz: 16 ms at most from one)."""

LEVEL1_MIN_ROWS = 4096
"""Blocks shorter than this take the second level only. The first level's anchors cost a
fixed ~1 ms a block (numpy calls on a few dozen samples) and its bounds ~0.5 us a sample:
measured on replay's blocks of a 300 s bag (~1000 rows each, a third of them near a
threshold), the first level cost 2.2 us a row against 1.4 for the second alone; the two were
even at 4000 rows; on the paper's seam (5002 rows, far from every threshold) 1.8 ms against 8."""

MEASURES = ('jacobian', 'wrist', 'elbow', 'shoulder')
"""The measures, in the order of the columns of SingularityScreen.lipschitz."""


def sure(lo: np.ndarray, hi: np.ndarray, enter: float, leave: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a measure held in [lo, hi] is surely below `enter` (the condition sets), surely
    above `leave` (it clears), and where neither nor surely between them (the exact check
    decides): (on, off, unsure), SING_MARGIN about each threshold."""
    eps = SING_MARGIN
    on, off = hi < enter - eps, lo > leave + eps
    unsure = ((lo < enter + eps) & ~on) | ((hi > leave - eps) & ~off)
    return on, off, unsure


class ScreenUnavailable(Exception):
    """The robot has joints the numpy forward kinematics does not model (then every sample
    goes to the exact check)."""


def _mm(a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """a @ m for a stack of rotations a (3, 3, N), samples last, and one matrix m (3, 3)."""
    out = np.empty(a.shape)
    for j in range(3):
        out[:, j] = a[:, 0] * m[0, j] + a[:, 1] * m[1, j] + a[:, 2] * m[2, j]
    return out


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a @ v for a stack a (3, 3, N) and one vector v (3,): (3, N). The zero components of v
    are skipped (link offsets are mostly along one axis): the same sums, without their zeros."""
    out = None
    for i in range(3):
        if v[i] != 0.0:
            term = a[:, i] * v[i]
            if out is None:
                out = term
            else:
                out += term
    return np.zeros(a.shape[:1] + a.shape[2:]) if out is None else out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for stacks of vectors (3, N)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def _inv_cond(sv: np.ndarray) -> np.ndarray:
    """The inverse condition number from singular values (rows, descending), as the detector
    takes it (0 for a zero matrix)."""
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(sv[:, 0] > 0.0, sv[:, -1] / sv[:, 0], 0.0)


SV_BOUND_ULPS = 1024.0
"""The error allowed the squared singular values of a scaled tool Jacobian J (6 x 6) found as
the eigenvalues of J^T J, in units of eps |J|_F^2: forming J^T J errs by at most ~6 eps |J|_F^2
(six-term dot products), LAPACK's symmetric eigensolver by a small multiple of eps |J^T J|_2
(backward stable), and Weyl's theorem moves each eigenvalue by no more than the sum."""


def _singular_bounds(jacs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(smin_lo, smin_hi, smax_lo, smax_hi), (m,) each: intervals holding the smallest and the
    largest singular value of each Jacobian of jacs (m, 6, nv), from the eigenvalues of J^T J.
    For the screen's anchors only: two thirds of the cost of np.linalg.svd on a stack of 6 x 6
    (the paper's seam's 158 anchors: 0.54 against 0.80 ms of thread CPU), and not the detector's
    own values (measure_rows' SVD), which the exact checks take."""
    gram = np.matmul(jacs.transpose(0, 2, 1), jacs)
    eig = np.linalg.eigvalsh(gram)  # ascending
    delta = SV_BOUND_ULPS * np.finfo(float).eps * np.einsum('mij,mij->m', jacs, jacs)
    lo_min, hi_min = np.maximum(eig[:, 0] - delta, 0.0), eig[:, 0] + delta
    lo_max, hi_max = np.maximum(eig[:, -1] - delta, 0.0), eig[:, -1] + delta
    return np.sqrt(lo_min), np.sqrt(hi_min), np.sqrt(lo_max), np.sqrt(hi_max)


def _inv_cond_interval(jt: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) holding each Jacobian's inverse condition number, for Jacobians jt (rows,
    cols, N) with the samples last: singular values of every step-th matrix (the anchors:
    lo = hi, the value), and in between Weyl's bound |s_i(J) - s_i(J_a)| <= |J - J_a|_F
    from the anchor before."""
    rows = jt.shape[-1]
    sv = np.linalg.svd(np.moveaxis(jt[:, :, ::step], -1, 0), compute_uv=False)
    smin, smax = np.repeat(sv[:, -1], step)[:rows], np.repeat(sv[:, 0], step)[:rows]
    # |J - J_a|_F^2 summed over the entries, samples contiguous (no transposed copy of jt).
    flat = jt.reshape(-1, rows)
    full = rows - rows % step
    d = np.empty(rows)
    if full:
        runs = flat[:, :full].reshape(flat.shape[0], -1, step)
        diff = runs - runs[:, :, :1]
        np.square(diff, out=diff)
        d[:full] = diff.sum(axis=0).reshape(-1)
    if full < rows:
        diff = flat[:, full:] - flat[:, full:full + 1]
        np.square(diff, out=diff)
        d[full:] = diff.sum(axis=0)
    np.sqrt(d, out=d)
    with np.errstate(divide='ignore', invalid='ignore'):
        lo = np.maximum(smin - d, 0.0) / (smax + d)
        hi = np.where(smax - d > 0.0, (smin + d) / (smax - d), np.inf)
    lo[::step] = hi[::step] = _inv_cond(sv)
    return lo, hi


class SingularityScreen:
    """The detector's singularity measures, approximately (numpy forward kinematics), for
    many samples: only to decide where the exact detector must run."""

    BLOCK = 4096
    """Samples per pass (the arrays of a pass stay in cache)."""

    def __init__(self, detector) -> None:
        model = detector._model
        self.model = model
        self.geo = detector._geometry
        self.tool = detector._tool
        self.arm = detector._arm_length_m
        self.joints = []  # (parent, R placement or None for I, p placement or None for 0, axis, K, K^2, q index)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            name = jm.shortname()
            if name in ('JointModelRX', 'JointModelRY', 'JointModelRZ'):
                axis = np.eye(3)['XYZ'.index(name[-1])]
            elif name == 'JointModelRevoluteUnaligned':
                axis = np.array(jm.extract().axis, dtype=float)
            else:
                raise ScreenUnavailable(f'joint type {name} not supported by the singularity screen')
            if model.nqs[j] != 1 or model.nvs[j] != 1:
                raise ScreenUnavailable('joint with more than one degree of freedom')
            x, y, z = axis
            k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
            pl = model.jointPlacements[j]
            rp, pp = np.array(pl.rotation), np.array(pl.translation)
            self.joints.append((model.parents[j], None if np.array_equal(rp, np.eye(3)) else rp,
                                pp if pp.any() else None, axis, k, k @ k, model.idx_qs[j]))
        frame = model.frames[self.tool]
        self.tool_joint = frame.parentJoint
        self.tool_p = np.array(frame.placement.translation)
        self.nv = model.nv
        if self.nv != len(self.joints):
            raise ScreenUnavailable('the singularity screen needs one velocity per joint')
        self.measures_of_arm = MEASURES if self.geo is not None else MEASURES[:1]
        self.lipschitz = self._lipschitz()

    def _lipschitz(self) -> np.ndarray | None:
        """L (nv, len(measures_of_arm)): between any two samples a and b, measure m changes by
        at most sum_i L[i, m] |q_b,i - q_a,i| (rad, m, or for the Jacobian's column: the
        Frobenius norm of J_b - J_a, J the scaled tool Jacobian), each L[i, m] bounding
        |d measure / d q_i| everywhere (so along the straight path from a to b). None when the
        chain is not the serial one these are derived for (every sample takes the second level).

        Turning joint i by dθ turns what comes after it rigidly about its axis, which passes
        through its frame's origin p_i: a direction after it by at most |dθ|, a point x by at
        most dist(x, axis i) |dθ| <= |x - p_i| |dθ|; what comes before it does not move.
        Bounds on distances are sums of the placements' lengths along the chain."""
        n = len(self.joints)
        if self.tool_joint != n or any(parent != j or iq != j for j, (parent, *_, iq) in enumerate(self.joints)):
            return None
        t = [np.zeros(3) if pp is None else pp for _, _, pp, *_ in self.joints]  # t[j - 1]: joint j's offset
        rp = [np.eye(3) if r is None else r for _, r, *_ in self.joints]
        axis = [a for *_, a, _, _, _ in self.joints]
        length = [float(np.linalg.norm(x)) for x in t]
        # rho[j - 1] >= |p_tool - p_j|.
        rho = [sum(length[j:]) + float(np.linalg.norm(self.tool_p)) for j in range(1, n + 1)]
        arm2 = self.arm ** 2
        # Column j of J is (a_j x (p_tool - p_j) / arm, a_j). Joint i < j turns it whole (it moves
        # by at most its norm, sqrt(1 + rho_j^2 / arm^2) per rad); joint i >= j moves only
        # p_tool, by at most rho_i per rad, so its linear part by rho_i / arm.
        jac = [math.sqrt(sum(1.0 + rho[j - 1] ** 2 / arm2 for j in range(i + 1, n + 1)) + i * rho[i - 1] ** 2 / arm2)
               for i in range(1, n + 1)]
        columns = [jac]
        geo = self.geo
        if geo is not None:
            # (geometry of _WristGeometry: joints 2, 3, 5; axes of 4 and 6; n == 6). Wrist: the
            # angle of the lines of axes 4 and 6. Joints 1-3 turn both, 4 turns axis 6 about
            # axis 4, 6 turns it about itself: only 5 changes it, by at most |dq5|.
            wrist = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
            # The wrist centre w = p5 + R5 c5 (c5 in joint 5's frame, c5 = c_par + c_perp about
            # axis 5) moves with joint 5 by dist(w, axis 5) = |c_perp|, with joint 4 by
            # dist(w, axis 4) <= |s_perp| + |c_perp|, s = t5 + Rp5 c_par in joint 4's frame, split
            # about axis 4; not with joint 6.
            c5 = np.asarray(geo.centre_in_j5, dtype=float)
            c_par = (c5 @ axis[4]) * axis[4]
            c_perp = float(np.linalg.norm(c5 - c_par))
            s = t[4] + rp[4] @ c_par
            s_par = (s @ axis[3]) * axis[3]
            s_perp = float(np.linalg.norm(s - s_par))
            moves4, moves5 = s_perp + c_perp, c_perp
            # f = w - p3 = R3 (t4 + Rp4 R4(q4) (s + ...)): |f| between f_min and f_max.
            f_min = float(np.linalg.norm(t[3] + rp[3] @ s_par)) - s_perp - c_perp
            f_max = length[3] + float(np.linalg.norm(s)) + c_perp
            if not f_min > 0.0:
                return None
            # Elbow: the angle of the lines of u = p3 - p2 and f. Joint 1 turns both, joint 2
            # (p2 on its axis) both; joint 3 (p3 on its axis) turns f, by at most |dq3|; joints
            # 4, 5 move w, turning f by at most |dw| / |f|.
            elbow = [0.0, 0.0, 1.0, moves4 / f_min, moves5 / f_min, 0.0]
            # Shoulder: the distance of w from axis 1, which joint 1 turns w about; joint 2 moves
            # w by at most |w - p2| <= |t3| + f_max per rad, joint 3 by |f| <= f_max.
            shoulder = [0.0, length[2] + f_max, f_max, moves4, moves5, 0.0]
            columns += [wrist, elbow, shoulder]
        return np.array(columns, dtype=float).T

    def measures(self, q_t: np.ndarray, thresholds) -> dict[str, np.ndarray]:
        """Per sample of q_t (nq, N) rad, samples last, an interval holding each measure:
        jacobian_lo, jacobian_hi (the inverse condition number), wrist_lo, wrist_hi, ...
        (those of measures_of_arm), (N,) each."""
        rows = q_t.shape[1]
        if self.lipschitz is None or rows < LEVEL1_MIN_ROWS:
            return self._runs(q_t, thresholds)
        # First level: the measures at the anchors, bounds from them in between.
        anchors = np.arange(0, rows, ANCHOR_ROWS)
        if anchors[-1] != rows - 1:
            anchors = np.append(anchors, rows - 1)
        at = self._kinematics(q_t[:, anchors])
        # Intervals of the anchors' singular values (not the values: a bound, at half an SVD's cost).
        smin_lo, smin_hi, smax_lo, smax_hi = _singular_bounds(np.moveaxis(at.pop('jt'), -1, 0))
        before = np.arange(rows) // ANCHOR_ROWS
        after = np.minimum(before + 1, len(anchors) - 1)
        # How far each sample is from its anchors, per measure: sum_i L_i |q_i - q_anchor,i|.
        reach = [self.lipschitz.T @ np.abs(q_t - q_t[:, anchors[side]]) for side in (before, after)]
        out: dict[str, np.ndarray] = {}
        unsure = np.zeros(rows, dtype=bool)
        for col, name in enumerate(self.measures_of_arm):
            lo = np.full(rows, -np.inf)
            hi = np.full(rows, np.inf)
            for side, d in zip((before, after), reach):
                d = d[col]
                if name == 'jacobian':
                    # Weyl: each singular value moves at most |J - J_anchor|_2 <= d (at the
                    # anchor itself d = 0: the interval of its own values).
                    with np.errstate(divide='ignore', invalid='ignore'):
                        lo_s = np.maximum(smin_lo[side] - d, 0.0) / (smax_hi[side] + d)
                        s1 = smax_lo[side] - d
                        hi_s = np.where(s1 > 0.0, (smin_hi[side] + d) / s1, np.inf)
                else:
                    m = at[name][side]
                    lo_s, hi_s = m - d, m + d
                np.maximum(lo, lo_s, out=lo)
                np.minimum(hi, hi_s, out=hi)
            out[f'{name}_lo'], out[f'{name}_hi'] = lo, hi
            enter, leave = self.thresholds_of(name, thresholds)
            unsure |= sure(lo, hi, enter, leave)[2]
        if unsure.any():
            # Second level, on the whole runs between two anchors where a bound reaches a threshold.
            runs = np.unique(np.flatnonzero(unsure) // ANCHOR_ROWS)
            idx = (runs[:, None] * ANCHOR_ROWS + np.arange(ANCHOR_ROWS)).reshape(-1)
            idx = idx[idx < rows]
            fine = self._runs(q_t[:, idx], thresholds)
            for key, value in fine.items():
                out[key][idx] = value
        return out

    def thresholds_of(self, name: str, thresholds) -> tuple[float, float]:
        """(enter, leave) of measure `name` (MEASURES) in JumpThresholds."""
        unit = {'jacobian': '', 'wrist': '_rad', 'elbow': '_rad', 'shoulder': '_m'}[name]
        return getattr(thresholds, f'{name}_enter{unit}'), getattr(thresholds, f'{name}_leave{unit}')

    def _runs(self, q_t: np.ndarray, thresholds) -> dict[str, np.ndarray]:
        """The second level: every sample's forward kinematics, BLOCK samples a pass."""
        rows = q_t.shape[1]
        parts = [self._measures(q_t[:, i:i + self.BLOCK], thresholds) for i in range(0, max(rows, 1), self.BLOCK)]
        if len(parts) == 1:
            return parts[0]
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def _kinematics(self, q_t: np.ndarray) -> dict[str, np.ndarray]:
        """The numpy forward kinematics of samples q_t (nq, N), samples last: 'jt' the scaled
        tool Jacobians (6, nv, N), world axes, samples last; and the wrist, elbow, shoulder
        measures (N,)."""
        rows = q_t.shape[1]
        sin_q, cos_q = np.sin(q_t), np.cos(q_t)
        # Forward kinematics with the samples last: rot[j] (3, 3, N), pos[j] (3, N), axes (3, N)
        rot: dict[int, np.ndarray] = {0: np.eye(3)[:, :, None]}
        pos: dict[int, np.ndarray] = {0: np.zeros((3, 1))}
        axes = {}
        for j, (parent, rp, pp, axis, k, kk, iq) in enumerate(self.joints, start=1):
            r_par, p_par = rot[parent], pos[parent]
            base = r_par if rp is None else _mm(r_par, rp)
            pos[j] = p_par if pp is None else p_par + _mv(r_par, pp)
            s_, c_ = sin_q[iq], cos_q[iq]
            which = np.flatnonzero(axis)
            if len(which) == 1 and abs(axis[which[0]]) == 1.0:
                # base @ R_axis(q): two columns turn, the axis column stays
                a0 = int(which[0])
                sign = float(axis[a0])
                if sign < 0.0:
                    s_ = -s_
                i1, i2 = (a0 + 1) % 3, (a0 + 2) % 3
                r = np.empty((3, 3, rows))
                b1, b2 = base[:, i1], base[:, i2]
                r[:, a0] = base[:, a0]
                # Written in place (each temporary of a (3, N) product costs as much as the product).
                c1, c2 = r[:, i1], r[:, i2]
                np.multiply(b1, c_, out=c1)
                c1 += b2 * s_
                np.multiply(b2, c_, out=c2)
                c2 -= b1 * s_
                rot[j] = r
                axes[j] = r[:, a0] if sign > 0.0 else -r[:, a0]
            else:
                # base @ (I + sin q K + (1 - cos q) K^2), Rodrigues
                b = np.broadcast_to(base, (3, 3, rows))
                rot[j] = b + s_ * _mm(b, k) + (1.0 - c_) * _mm(b, kk)
                axes[j] = _mv(rot[j], axis)
        tj = self.tool_joint
        p_tool = pos[tj] + _mv(rot[tj], self.tool_p)
        nv = self.nv
        # The Jacobian at the tool point, world axes, linear rows / arm length: (N, 6, nv)
        jt = np.empty((6, nv, rows))  # samples last, as the kinematics: no transposed copy
        inv_arm = 1.0 / self.arm
        for j in range(1, nv + 1):
            a = axes[j]
            lin = jt[:3, j - 1]
            lin[...] = _cross(a, p_tool - pos[j])
            lin *= inv_arm
            jt[3:, j - 1] = a
        out: dict[str, np.ndarray] = {'jt': jt}
        geo = self.geo
        if geo is not None:
            a4 = axes[geo.v4 + 1]
            a6 = axes[geo.v6 + 1]
            c = _cross(a4, a6)
            out['wrist'] = np.arctan2(np.sqrt((c * c).sum(0)), np.abs((a4 * a6).sum(0)))
            w = pos[geo.j5] + _mv(rot[geo.j5], np.asarray(geo.centre_in_j5, dtype=float))
            p2, p3 = pos[geo.j2], pos[geo.j3]
            u = np.broadcast_to(p3 - p2, (3, rows))
            un = np.sqrt((u * u).sum(0))
            un = np.where(un == 0.0, 1.0, un)
            u = u / un
            f = w - p3
            along = (f * u).sum(0)
            o = f - along * u
            out['elbow'] = np.arctan2(np.sqrt((o * o).sum(0)), np.abs(along))
            p1, a1 = (np.array(v, dtype=float) for v in geo.axis1)
            v = w - p1[:, None]
            along = a1 @ v
            o = v - along * a1[:, None]
            out['shoulder'] = np.sqrt((o * o).sum(0))
        return out

    def _measures(self, q_t: np.ndarray, thresholds) -> dict[str, np.ndarray]:
        """The second level (see measures()) of samples q_t (nq, N): the wrist, elbow and
        shoulder measures of each (lo = hi), and an interval holding the inverse condition number."""
        out = self._kinematics(q_t)
        jt = out.pop('jt')
        rows = q_t.shape[1]
        # Inverse condition number: exact singular values every SVD_ANCHOR-th sample, and in
        # between Weyl's bound |s_i(J) - s_i(J_a)| <= |J - J_a|_F gives an interval; the
        # singular values are computed where that interval reaches a threshold.
        enter, leave = thresholds.jacobian_enter, thresholds.jacobian_leave
        lo, hi = _inv_cond_interval(jt, SVD_ANCHOR)
        need = sure(lo, hi, enter, leave)[2]
        if need.any():
            # Where an interval reaches a threshold: anchors every SVD_SUB-th sample of those
            # SVD_ANCHOR-sample runs (an interval as tight as both), then the exact values.
            runs = np.unique(np.flatnonzero(need) // SVD_ANCHOR)
            at = (runs[:, None] * SVD_ANCHOR + np.arange(SVD_ANCHOR)).reshape(-1)
            at = at[at < rows]
            lo2, hi2 = _inv_cond_interval(jt[:, :, at], SVD_SUB)
            lo[at] = np.maximum(lo[at], lo2)
            hi[at] = np.minimum(hi[at], hi2)
            idx = at[sure(lo[at], hi[at], enter, leave)[2]]
            if len(idx):
                lo[idx] = hi[idx] = _inv_cond(np.linalg.svd(np.moveaxis(jt[:, :, idx], -1, 0), compute_uv=False))
        out['jacobian_lo'], out['jacobian_hi'] = lo, hi
        for name in MEASURES[1:]:
            if name in out:
                value = out.pop(name)
                out[f'{name}_lo'] = out[f'{name}_hi'] = value
        return out
