"""Subscriptions whose messages are sized before Python holds them: joint_states and tool_wrench.

rclpy takes a raw message holding the GIL while it copies it three times (rmw's buffer, the
serialized message, the bytes object), so a message far over its byte cap stalls the control
loop before the node can look at its size: a joint_states of 10^6 names (27.6 MB) held the GIL
60-70 ms per message on this machine (bench/bench_take_cost.py), the loop's longest gap at 500
Hz 52-112 ms (bench/bench_big_inputs.py, phase joint_states_names_1e6).

Here a thread of the node takes them instead, with rcl_take_serialized_message called through
ctypes, which releases the GIL for the call: rmw's copies (and their page faults) happen while
the loop runs. The thread then looks at the length: a message over its cap is counted and
dropped unread, never copied into a Python object (its buffer is given back, so RSS does not
keep it); one under it is copied into bytes (a few hundred bytes for the arm's state) and put
in its topic's inbox that the loop's thread empties (TorqueNode._drain_inputs). The messages are the
same bytes rclpy would have given the callback, in the same order.

This reaches inside rclpy (its C subscription handle, _rclpy.WaitSet) and rcl's C API, so it is
here only, behind supported(): the rclpy release it was written and tested against (7.x, Jazzy)
and the symbols it calls. Anywhere else the node subscribes as before (the executor takes) and
says so in its log.
"""

from __future__ import annotations

from collections import deque
import ctypes
from dataclasses import dataclass
import re
import threading
import time
from typing import Callable

SUPPORTED_RCLPY_MAJOR = 7
"""rclpy's major version (ROS 2 Jazzy) whose handle and wait set this module uses."""

SMALL_BUFFER_BYTES = 64 * 1024
"""The take buffer's size after a message over its cap: the big one's pages go back."""


class _Allocator(ctypes.Structure):  # rcutils/allocator.h: rcutils_allocator_t
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils/types/uint8_array.h: rcl_serialized_message_t
    _fields_ = [('buffer', ctypes.c_void_p), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # rcl/types.h

REFUSED_KEPT = 4096
"""Refusals kept for the loop's thread to count (see CappedReader)."""

TAKE_ERROR_PAUSE_S = 0.001
"""The reader's pause after a take that rcl failed with an error, s."""
_MESSAGE_INFO_BYTES = 512  # rmw_message_info_t is ~80 bytes: room to spare, never read


def rclpy_version() -> str | None:
    """rclpy's version from its package.xml: in the install prefix above the rclpy module
    (/opt/ros/jazzy/share/rclpy in a ROS install, the venv's share/rclpy for the PyPI wheels)."""
    import os

    import rclpy

    here = os.path.dirname(os.path.abspath(rclpy.__file__))
    for _ in range(5):
        here = os.path.dirname(here)
        try:
            with open(os.path.join(here, 'share', 'rclpy', 'package.xml'), encoding='utf-8') as f:
                found = re.search(r'<version>\s*([^<\s]+)\s*</version>', f.read())
            return found.group(1) if found else None
        except OSError:
            continue
    return None


@dataclass
class _Rcl:
    take: Callable
    init: Callable
    fini: Callable
    resize: Callable
    reset_error: Callable
    allocator: _Allocator


_RCL: _Rcl | None = None


def supported() -> str | None:
    """None if this module can take here; else why not (the node then lets the executor take)."""
    global _RCL
    version = rclpy_version()
    if version is None or not version.split('.')[0].isdigit() or int(version.split('.')[0]) != SUPPORTED_RCLPY_MAJOR:
        return f'rclpy {version or "of unknown version"}, not {SUPPORTED_RCLPY_MAJOR}.x (Jazzy)'
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    if not hasattr(_rclpy.Subscription, 'pointer') or not hasattr(_rclpy, 'WaitSet'):
        return 'rclpy has no subscription pointer or wait set'
    if _RCL is None:
        try:
            # dlopen by soname finds the libraries rclpy has loaded already.
            rcl, rcutils = ctypes.CDLL('librcl.so'), ctypes.CDLL('librcutils.so')
            take = rcl.rcl_take_serialized_message
            take.argtypes = (ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.c_void_p, ctypes.c_void_p)
            take.restype = ctypes.c_int
            get_allocator = rcutils.rcutils_get_default_allocator
            get_allocator.restype = _Allocator
            init, fini, resize = (rcutils.rcutils_uint8_array_init, rcutils.rcutils_uint8_array_fini,
                                  rcutils.rcutils_uint8_array_resize)
            init.argtypes = (ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator))
            fini.argtypes = (ctypes.POINTER(_Uint8Array),)
            resize.argtypes = (ctypes.POINTER(_Uint8Array), ctypes.c_size_t)
            for f in (init, fini, resize):
                f.restype = ctypes.c_int
            reset_error = rcutils.rcutils_reset_error
            reset_error.argtypes, reset_error.restype = (), None
            _RCL = _Rcl(take, init, fini, resize, reset_error, get_allocator())
        except (OSError, AttributeError) as err:
            return f'rcl not reachable through ctypes ({err})'
    return None


@dataclass(frozen=True)
class TooBig:
    """A message refused unread: its topic and size, bytes."""

    topic: str
    size_bytes: int


class CappedReader:
    """One thread taking the given subscriptions: each message's bytes end in its topic's
    deque in `inboxes`, each one over its cap as a TooBig in `refused`, and wake() is called
    after each (from this thread).

    topics: (topic as the node resolves it, message type, QoS profile, cap in bytes) each.
    The subscriptions belong to `node` (they show in its graph as any other), but no executor
    sees them. Each topic's inbox is bounded: when the loop's thread falls more than `depth`
    messages of it behind, its oldest go (as DDS's KEEP_LAST drops them when nobody takes); a
    flood on one topic never pushes out another's. `refused` is bounded far above what can
    come between two cycles (REFUSED_KEPT messages over a 1 KiB cap at least), so every
    refusal is counted.
    """

    def __init__(self, node, topics, *, depth: int, wake: Callable[[], None] = lambda: None) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_for_type_support

        why = supported()
        if why:
            raise RuntimeError(why)
        self._rclpy = _rclpy
        self._node = node
        self._subs = []
        for topic, msg_type, qos, cap in topics:
            check_for_type_support(msg_type)
            with node.handle:
                sub = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
            self._subs.append((topic, sub, cap))
        self.inboxes: dict[str, deque] = {topic: deque(maxlen=max(1, depth)) for topic, _, _ in self._subs}
        self.refused: deque = deque(maxlen=REFUSED_KEPT)
        self.take_errors = 0  # takes rcl failed with an error (not "nothing to take"), since the start
        self._wake = wake
        self._stop = _rclpy.GuardCondition(node.context.handle)
        self._stopping = False
        self._buffer = _Uint8Array()
        if _RCL.init(ctypes.byref(self._buffer), SMALL_BUFFER_BYTES, ctypes.byref(_RCL.allocator)) != _RCL_RET_OK:
            raise RuntimeError('cannot allocate the take buffer')
        self._info = ctypes.create_string_buffer(_MESSAGE_INFO_BYTES)
        self.error: str | None = None  # why the thread ended early (the node reports it)
        self._thread = threading.Thread(target=self._run, name='capped_reader', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the thread (within one wait), then the subscriptions."""
        self._stopping = True
        try:
            self._stop.trigger_guard_condition()
        except Exception:  # noqa: BLE001 - a context already shut down: the wait has ended
            pass
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if not self._thread.is_alive() and self._subs:
            for _, sub, _ in self._subs:
                sub.destroy_when_not_in_use()
            self._stop.destroy_when_not_in_use()
            _RCL.fini(ctypes.byref(self._buffer))
            self._subs = []

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as err:  # noqa: BLE001 - reported by the node (its inputs stop: stale)
            if not self._stopping:
                self.error = f'{type(err).__name__}: {err}'
                self._wake()

    def _loop(self) -> None:
        _rclpy = self._rclpy
        wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, self._node.context.handle)
        buffer, info, take, refused, wake = self._buffer, self._info, _RCL.take, self.refused, self._wake
        ref = ctypes.byref(buffer)
        while not self._stopping:
            wait_set.clear_entities()
            for _, sub, _ in self._subs:
                wait_set.add_subscription(sub)
            wait_set.add_guard_condition(self._stop)
            wait_set.wait(-1)  # (the GIL released)
            if self._stopping:
                return
            ready = wait_set.get_ready_entities('subscription')  # (their handles' pointers)
            for topic, sub, cap in self._subs:
                if sub.pointer not in ready:
                    continue
                inbox = self.inboxes[topic]
                while not self._stopping:  # every message waiting, in order
                    with sub:
                        ret = take(sub.pointer, ref, info, None)  # (ctypes: the GIL released)
                    if ret != _RCL_RET_OK:
                        if ret != _RCL_RET_SUBSCRIPTION_TAKE_FAILED:  # (that one: none left)
                            # rcl's error state is this thread's: reset, or the next one is
                            # printed as overwriting it. A pause: no busy loop on a failing take.
                            self.take_errors += 1
                            _RCL.reset_error()
                            time.sleep(TAKE_ERROR_PAUSE_S)
                        break
                    size = buffer.buffer_length
                    if size > cap:
                        refused.append(TooBig(topic, size))
                        if buffer.buffer_capacity > SMALL_BUFFER_BYTES:
                            _RCL.resize(ref, SMALL_BUFFER_BYTES)
                    else:
                        inbox.append(ctypes.string_at(buffer.buffer, size))
                    wake()

    def alive(self) -> bool:
        return self._thread.is_alive()

