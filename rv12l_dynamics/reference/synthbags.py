"""Recorded-style bags of planned motions, for tests and scripts: the runtime's own writer
of them (rv12l_dynamics.bags.tracking, which `rv12l plan -o` uses), under the name the tests know."""

from rv12l_dynamics.bags.tracking import EPOCH_NS, Recording, SynthBagError, write_recording

__all__ = ['EPOCH_NS', 'Recording', 'SynthBagError', 'write_recording']
