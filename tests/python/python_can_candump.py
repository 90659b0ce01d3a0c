"""Writes a candump -L log with python-can's own writer, as users record
with it: the frames given as ID#DATA arguments, on channel can0.

Usage: python_can_candump.py OUT.log ID#DATA...
"""

import sys

import can

with can.CanutilsLogWriter(sys.argv[1], channel="can0") as writer:
    for i, spec in enumerate(sys.argv[2:]):
        ident, data = spec.split("#")
        writer.on_message_received(
            can.Message(
                timestamp=1700000000.0 + i * 0.01,
                arbitration_id=int(ident, 16),
                is_extended_id=len(ident) == 8,
                data=bytes.fromhex(data),
            )
        )
