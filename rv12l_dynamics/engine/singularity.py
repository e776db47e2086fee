"""The singularity measures of the jump detector for many samples at once, approximately:
a numpy forward kinematics of the whole block with the samples last, and an interval holding
each Jacobian's inverse condition number. Only to decide where the exact per-sample
measures (JumpDetector, Pinocchio) must run: a value within SING_MARGIN of a threshold, or
an interval reaching one, sends its sample to the exact check.
"""

from __future__ import annotations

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

    def measures(self, q: np.ndarray, thresholds) -> dict[str, np.ndarray]:
        """Per sample: wrist, elbow, shoulder (approximate values) and jacobian_lo, jacobian_hi
        (an interval holding the inverse condition number)."""
        rows = len(q)
        parts = [self._measures(q[i:i + self.BLOCK], thresholds) for i in range(0, max(rows, 1), self.BLOCK)]
        if len(parts) == 1:
            return parts[0]
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def _measures(self, q: np.ndarray, thresholds) -> dict[str, np.ndarray]:
        rows = len(q)
        qt = np.ascontiguousarray(q.T)
        sin_q, cos_q = np.sin(qt), np.cos(qt)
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
        out: dict[str, np.ndarray] = {}
        # Inverse condition number: exact singular values every SVD_ANCHOR-th sample, and in
        # between Weyl's bound |s_i(J) - s_i(J_a)| <= |J - J_a|_F gives an interval; the
        # singular values are computed where that interval reaches a threshold.
        enter, leave = thresholds.jacobian_enter, thresholds.jacobian_leave
        eps = SING_MARGIN

        def straddles(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
            return ((lo < enter + eps) & (hi > enter - eps)) | ((lo < leave + eps) & (hi > leave - eps))

        lo, hi = _inv_cond_interval(jt, SVD_ANCHOR)
        need = straddles(lo, hi)
        if need.any():
            # Where an interval reaches a threshold: anchors every SVD_SUB-th sample of those
            # SVD_ANCHOR-sample runs (an interval as tight as both), then the exact values.
            runs = np.unique(np.flatnonzero(need) // SVD_ANCHOR)
            at = (runs[:, None] * SVD_ANCHOR + np.arange(SVD_ANCHOR)).reshape(-1)
            at = at[at < rows]
            lo2, hi2 = _inv_cond_interval(jt[:, :, at], SVD_SUB)
            lo[at] = np.maximum(lo[at], lo2)
            hi[at] = np.minimum(hi[at], hi2)
            idx = at[straddles(lo[at], hi[at])]
            if len(idx):
                lo[idx] = hi[idx] = _inv_cond(np.linalg.svd(np.moveaxis(jt[:, :, idx], -1, 0), compute_uv=False))
        out['jacobian_lo'], out['jacobian_hi'] = lo, hi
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
