"""python-can's slcan interface, as users drive a motor behind a CANable:
opens PORT at 1 Mbit/s, sends the frames given as ID#DATA, then prints
every frame received for SECONDS as ID#DATA lines.

Usage: python_can_slcan.py PORT SECONDS ID#DATA...
"""

import sys
import time

import can

bus = can.interface.Bus(interface="slcan", channel=sys.argv[1], bitrate=1000000, sleep_after_open=0)
try:
    for spec in sys.argv[3:]:
        ident, data = spec.split("#")
        bus.send(can.Message(arbitration_id=int(ident, 16), is_extended_id=len(ident) == 8, data=bytes.fromhex(data)))
    until = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < until:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
            print(f"{ident}#{msg.data.hex().upper()}", flush=True)
finally:
    bus.shutdown()
