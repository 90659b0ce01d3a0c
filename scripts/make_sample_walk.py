#!/usr/bin/env python3
"""Writes data/sample-walk.csv: 60 s of a synthetic hip flexion angle shaped
like real level walking (asymmetric swing and stance, a doubled valley, a
heel-strike bump, 4 % step-to-step scatter, 0.5 deg noise, 100 Hz with
jitter and a few dropouts, one 6 s stop), for trying `exohal phase`.

Deterministic: run it again and the file is the same.
"""
import math
import random

random.seed(20261213)
rows = []
t = 0.0
cycle_start, period, amp = 0.0, 1.05, 20.0
stop = (30.0, 36.0)
while t < 60.0:
    if stop[0] <= t < stop[1]:
        hip = 6.0 + 0.3 * math.sin(0.5 * t)
        cycle_start = stop[1]
    else:
        while t >= cycle_start + period:
            cycle_start += period
            period = 1.05 * (1 + 0.04 * random.gauss(0, 1))
            amp = 20.0 * (1 + 0.04 * random.gauss(0, 1))
        p = (t - cycle_start) / period
        r = 0.38
        w = p / (2 * r) if p < r else 0.5 + (p - r) / (2 * (1 - r))
        dp = p - 1 if p > 0.5 else p
        hip = 10.0 - amp * math.cos(2 * math.pi * w)
        hip += 2.0 * math.exp(-((dp / 0.035) ** 2)) + 2.0 * math.exp(-(((p - r - 0.06) / 0.02) ** 2))
    rows.append((t, hip + random.gauss(0, 0.5)))
    t += 0.01 * (1 + 0.4 * (random.random() - 0.5))
    if random.random() < 0.005:
        t += 0.03 + 0.07 * random.random()

with open("data/sample-walk.csv", "w") as f:
    f.write("t_s,hip_deg\n")
    for t, hip in rows:
        f.write(f"{t:.4f},{hip:.3f}\n")
