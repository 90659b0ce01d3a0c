"""Adafruit's CircuitPython BNO055 UART driver, unmodified, against a port.

Usage: adafruit_bno055_probe.py PORT. Prints one JSON object of what the
driver read; the Rust test checks it.
"""

import json
import math
import sys

import adafruit_bno055
import serial

uart = serial.Serial(sys.argv[1], 115200, timeout=0.2)
sensor = adafruit_bno055.BNO055_UART(uart)  # chip id, reset, NDOF mode
out = {
    "mode": sensor.mode,
    "temperature": sensor.temperature,
    "calibration_status": list(sensor.calibration_status),
    "euler": list(sensor.euler),
    "quaternion": list(sensor.quaternion),
    "gyro": list(sensor.gyro),
    "gravity": list(sensor.gravity),
    "acceleration": list(sensor.acceleration),
    "accel_range": sensor.accel_range,
}
# A page-1 configuration register, through CONFIG mode and back.
sensor.accel_range = adafruit_bno055.ACCEL_8G
out["accel_range_after"] = sensor.accel_range
out["mode_after"] = sensor.mode
out["quaternion_norm"] = math.sqrt(sum(q * q for q in sensor.quaternion))
print(json.dumps(out))
