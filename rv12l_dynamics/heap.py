"""The C heap of a process that evaluates blocks of samples: kept between blocks, not handed
back to the kernel after each one.

A block's numpy temporaries are large (a (5000, 6) array is 240 kB) and short-lived. glibc's
malloc serves them from the top of the heap and, when they are freed, trims that top back to
the kernel once more than its threshold is free; the next block touches the same addresses
again as new pages. Measured here on the preview of the paper's 5 s seam at 1 kHz (5002 rows,
bench/bench_preview.py's path, one thread): 900 minor page faults and ~2 ms of system time per
preview, of ~15 ms of CPU; with the top of the heap kept (M_TOP_PAD), 17 faults and ~0.05 ms.
The same holds for the worker thread's arena (glibc trims those to the same pad).

The pad is sized for the largest message torque_node takes before it can look at its size:
rclpy copies a raw message three times while it holds the GIL (bench/bench_take_cost.py), so a
27.6 MB joint_states (10^6 names, far over inputs.max_message_bytes) touched 20 000 fresh pages
and held the GIL 60-70 ms on this machine, each time; with the pad holding all three copies (128
MiB: 64 MiB held only one) the next such message took 0 faults and 9-10 ms there (the first
still pays its faults). In the node (bench_big_inputs.py, phase joint_states_names_1e6_again) the
gap it made fell from 71-85 ms to 12-65 ms: less, not always small.

What it costs: the heap's pages once touched stay resident up to HEAP_PAD_BYTES beyond what is
in use (the largest block's temporaries: a preview evaluates preview.CHUNK_ROWS rows at most
at once, replay its blocks; in the node, after such a message, its copies), instead of going
back after each block. Nothing is touched in advance: a process that never needs the pad's
pages never holds them.
"""

from __future__ import annotations

import ctypes
import sys

HEAP_PAD_BYTES = 128 << 20
"""How much free memory glibc keeps at the top of a heap (M_TOP_PAD), bytes."""

_M_TOP_PAD = -2  # glibc's malloc.h


def keep_heap(pad_bytes: int = HEAP_PAD_BYTES) -> bool:
    """Have glibc's malloc keep pad_bytes free at the top of each heap (the main one and the
    threads' arenas) instead of trimming it after each block; True if it took it (False: not
    glibc, e.g. macOS or musl, where nothing changes). Once per process, before the work."""
    if not sys.platform.startswith('linux'):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False  # a libc without mallopt
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return mallopt(_M_TOP_PAD, int(pad_bytes)) == 1
