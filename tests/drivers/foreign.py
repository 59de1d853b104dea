"""Nodes nobody here wrote: canopen's ``LocalNode`` (SDO server, NMT slave, heartbeat producer) built from a
third-party device file, on python-can's virtual bus.

``LocalNode`` sends no boot-up of its own; ``BootingNode`` adds the one thing a real node does on NMT reset
communication / reset node: restore the communication objects, send the boot-up, enter pre-operational, which
starts canopen's heartbeat producer at 0x1017 (a DCF's stored value, e.g. 100 ms in prbt_0_1.dcf): so the
first heartbeat follows the boot-up at once, as on a real drive.
"""

from __future__ import annotations

from pathlib import Path

import canopen

from ductpaint.drivers.bus import virtual_bus

NMT_RESET_NODE, NMT_RESET_COMM, NMT_ENTER_PRE_OPERATIONAL = 0x81, 0x82, 0x80


class BootingNode:
    def __init__(self, channel: str, node_id: int, device_file: Path) -> None:
        self.network = canopen.Network(virtual_bus(channel))
        self.node = canopen.LocalNode(node_id, canopen.import_od(str(device_file), node_id))
        self.network.add_node(self.node)
        od = self.node.object_dictionary
        if 0x6064 in od and od[0x6064].default is None:  # a live value in a drive; a file has none to give
            self.node.set_data(0x6064, 0, od[0x6064].encode_raw(0), check_writable=False)
        self.network.subscribe(0, self._on_nmt)
        self.bootups = 0
        self.network.connect()  # the bus is given: this starts canopen's Notifier on it

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) >= 2 and data[1] in (0, self.node.id) and data[0] in (NMT_RESET_NODE, NMT_RESET_COMM):
            store = self.node.data_store
            for index in [i for i in store if 0x1000 <= i < 0x2000]:
                del store[index]
            self.node.nmt.send_command(NMT_RESET_COMM)  # state 0: canopen sends the boot-up "7xx 00"
            self.node.nmt.send_command(NMT_ENTER_PRE_OPERATIONAL)  # heartbeat producer starts at 0x1017
            self.bootups += 1

    def close(self) -> None:
        self.node.nmt.stop_heartbeat()
        self.network.disconnect()
