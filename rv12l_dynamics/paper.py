"""The source paper's worked examples as data (Liu et al., 2002, section 3.3).

One home for the numbers the tests, the shipped bags and the demo use, typed as the paper
prints them: metres, degrees (A, O, T with R = Rz(A) Ry(O) Rx(T)), m/s, deg/s, N, N m.
"""

from __future__ import annotations

# Example 3.3.1: one instant.
POINT_POSE = ((0.3, -0.6, 1.8), (20.0, 40.0, 60.0))
"""Hand position (m) and orientation A, O, T (deg)."""
POINT_TWIST = ((0.34, -0.46, 0.13), (34.0, 76.0, 25.0))
"""Hand linear velocity (m/s) and angular velocity (deg/s)."""
POINT_ACCEL = ((0.12, -0.15, 0.067), (23.0, 34.0, 18.0))
"""Hand linear acceleration (m/s^2) and angular acceleration (deg/s^2)."""
POINT_WRENCH = ((134.0, -234.0, 546.0), (2446.0, 2456.0, 1757.0))
"""External force (N) and moment (N m) on the hand."""

# Example 3.3.2: a whole seam.
SEAM_START = ((0.5, 0.4, 1.7), (30.0, 50.0, 60.0))
"""Start pose: position (m), A, O, T (deg)."""
SEAM_END = ((0.3, -0.7, 1.9), (20.0, -30.0, 50.0))
"""End pose: position (m), A, O, T (deg)."""
SEAM_DURATION_S = 5.0
SEAM_DT_S = 0.01
SEAM_Q0_JUMP_DEG = (-130.02, -2.95, 70.594, 72.93, -81.23, -68.48)
"""The initial joint values whose seam jumps (the paper's figs. 4-5), deg."""
SEAM_Q0_SMOOTH_DEG = (49.977, 67.675, 70.594, 94.864, 71.475, 32.93)
"""The initial joint values whose seam is smooth (figs. 6-7), deg."""
