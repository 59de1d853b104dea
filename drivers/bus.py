"""The CAN bus from the cell configuration, through python-can: ``socketcan``/``can0`` on the cell,
``virtual`` in tests and simulated runs, ``vcan0`` where a laptop has one. Switching is configuration, not
code.
"""

from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus, channels_lock

from ductpaint.cell import BusConfig
from ductpaint.drivers.errors import DriveFault

_Message = can.Message


class FastVirtualBus(VirtualBus):
    """python-can's ``virtual`` interface (same channels, queues and semantics: every other bus instance on
    the channel gets its own copy of the frame, stamped with the send time, ``channel`` and ``is_rx``), with
    the copy made by the ``Message`` constructor instead of ``copy.deepcopy`` (a quarter of the cost; the
    deep copy was the largest single item of a lock-step cycle). Instances interoperate with plain
    ``can.Bus(interface="virtual")`` ones on the same channel.

    Its receive queue is a ``queue.SimpleQueue`` (C, no Python-level lock and condition) when the queue is
    unbounded (``rx_queue_size=0``, the default): same FIFO order, same ``put``/``get`` calls."""

    def __init__(self, channel="channel-0", **kwargs) -> None:
        super().__init__(channel=channel, **kwargs)
        if not kwargs.get("rx_queue_size"):
            with channels_lock:
                fast: queue.SimpleQueue = queue.SimpleQueue()
                self.channel[next(i for i, q in enumerate(self.channel) if q is self.queue)] = fast
                self.queue = fast  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # the cyclic path polls (timeout 0): without filters that is one queue look-up; else python-can's
        if timeout == 0 and not self._filters:
            if not self._open:
                self._check_if_open()  # raises
            try:
                return self.queue.get_nowait()
            except queue.Empty:
                return None
        return super().recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            self._check_if_open()  # raises
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        own_queue, own_too, channel_id = self.queue, self.receive_own_messages, self.channel_id
        for bus_queue in self.channel:
            own = bus_queue is own_queue
            if own and not own_too:
                continue
            copy = _Message(timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
                            msg.is_error_frame, channel_id, msg.dlc, bytearray(msg.data), msg.is_fd,
                            not own, msg.bitrate_switch, msg.error_state_indicator)
            try:
                bus_queue.put(copy, True, timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


    def send_fresh(self, msg: can.Message) -> None:
        """``send`` for a frame the caller built for this one send and never touches again: the last receiver
        gets ``msg`` itself (stamped like a copy), the others copies."""
        if not self._open:
            self._check_if_open()  # raises
        ch = self.channel
        if len(ch) != 2 or self.receive_own_messages:
            self.send(msg)  # copies for every receiver
            return
        other = ch[1] if ch[0] is self.queue else ch[0]
        if not self.preserve_timestamps:
            msg.timestamp = time.time()
        msg.channel = self.channel_id
        msg.is_rx = True
        other.put(msg)


def virtual_bus(channel: str, **kwargs) -> can.BusABC:
    """A bus on python-can's virtual interface (:class:`FastVirtualBus`)."""
    return FastVirtualBus(channel=channel, **kwargs)


def open_bus(bus: BusConfig, **overrides) -> can.BusABC:
    """A python-can bus for ``bus`` (interface, channel, bit rate); ``overrides`` go to ``can.Bus``
    (``interface=``, ``channel=``, ``receive_own_messages=``...)."""
    kwargs = {"interface": bus.interface, "channel": bus.channel, "bitrate": bus.bitrate} | overrides
    try:
        if kwargs["interface"] == "virtual":
            return virtual_bus(**{k: v for k, v in kwargs.items() if k not in ("interface", "bitrate")})
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        hint = ""
        if kwargs["interface"] == "socketcan":
            hint = (
                f": is the interface up? (ip link set {kwargs['channel']} up type can bitrate "
                f"{kwargs['bitrate']}, or the systemd-networkd unit)"
            )
        raise DriveFault(f"bus {kwargs['interface']}/{kwargs['channel']}: cannot open: {exc}{hint}") from None
