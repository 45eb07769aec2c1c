#!/usr/bin/env python3
"""Machine-pause probe for benches/soak.sh: sleeps 2 ms at a time for DURATION seconds and writes,
per 5-second window, the worst oversleep in ms (CSV `elapsed_s,worst_ms` to OUT).

Run under `chrt -f` (real-time priority), it preempts every normal process, so a long
oversleep is the whole machine not running (the hypervisor holding the vCPUs, or the kernel),
not the server or the load generator taking the cores.

Usage: pause_probe.py DURATION OUT
"""

import sys
import time


def main():
    duration, out = float(sys.argv[1]), sys.argv[2]
    start = time.monotonic()
    window, worst = 0, 0.0
    with open(out, "w") as f:
        f.write("elapsed_s,worst_ms\n")
        while (now := time.monotonic()) - start < duration:
            time.sleep(0.002)
            late = (time.monotonic() - now - 0.002) * 1e3
            worst = max(worst, late)
            if int((time.monotonic() - start) // 5) != window:
                f.write(f"{window * 5},{worst:.1f}\n")
                f.flush()
                window, worst = int((time.monotonic() - start) // 5), 0.0


if __name__ == "__main__":
    main()
