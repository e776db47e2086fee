"""The C heap kept between blocks (heap.keep_heap): a block's numpy temporaries no longer
page-fault each time the heap's top was handed back to the kernel."""

from __future__ import annotations

import subprocess
import sys

import pytest

BLOCKS = '''
import resource, sys
import numpy as np
if sys.argv[1] == 'keep':
    from rv12l_dynamics.heap import keep_heap
    assert keep_heap()
a = np.random.default_rng(0).standard_normal((5000, 6))  # a block's rows: 240 kB arrays
def block():
    for _ in range(10):
        b = np.abs(a - 1.0)
        c = np.ascontiguousarray(b.T) * 2.0
        del b, c
block()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    block()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
'''


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc malloc')
def test_a_kept_heap_serves_the_next_block_without_page_faults():
    def faults(mode: str) -> int:
        out = subprocess.run([sys.executable, '-c', BLOCKS, mode], capture_output=True, text=True, check=True)
        return int(out.stdout)
    # glibc trims the heap's top after each block: its pages come back as new ones (72 000
    # faults here); kept, none after the first block.
    if faults('default') < 100:
        pytest.skip('this malloc does not hand the heap back between blocks')
    assert faults('keep') < 100
