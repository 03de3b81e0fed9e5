#!/usr/bin/env python3
"""Stalls both CPUs now and then, as a busy shared host does, to reproduce
what real-time tests see there.

    sudo python3 tools/host-stalls.py SPIN_MS PERIOD_MS SECONDS

One process per CPU, pinned to it, at SCHED_FIFO priority 90 (above the
bridge's and the emulator's 80): each spins for SPIN_MS, then sleeps for
0.5-1.5 x PERIOD_MS (a random phase per CPU, so the stalls of the two CPUs
overlap only sometimes), for SECONDS. Needs root (SCHED_FIFO). The kernel's
RT throttling (sched_rt_runtime_us, 95 % by default) bounds it.

How it was used: `5 100 40` beside the zenoh closed-loop test
(`cargo test --release --test zenoh_rig -- --exact
closed_loop_over_zenoh_reproduces_the_simulated_cab_within_ten_percent
--nocapture`) reproduced a CI failure. With the emulated servo holding from
the third silent tick, the run held for 180 steps and put the floors 42 %
over the model. With the 10-tick wait, it held for 0 steps and the floors
stayed within 0.2 %. `25 300 14` still holds (about 300 steps), and the
test retakes that run.
"""

import os
import random
import sys
import time


def spinner(cpu, spin_s, period_s, until):
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(90))
    while time.monotonic() < until:
        time.sleep(random.uniform(0.5, 1.5) * period_s)
        t0 = time.monotonic()
        while time.monotonic() - t0 < spin_s:
            pass


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    try:
        spin_ms, period_ms, seconds = (float(a) for a in sys.argv[1:])
    except ValueError:
        sys.exit(f"host-stalls: SPIN_MS PERIOD_MS SECONDS must be numbers, got {sys.argv[1:]}")
    if not (0 < spin_ms < period_ms) or seconds <= 0:
        sys.exit("host-stalls: need 0 < SPIN_MS < PERIOD_MS and SECONDS > 0")
    until = time.monotonic() + seconds
    children = []
    for cpu in sorted(os.sched_getaffinity(0)):
        pid = os.fork()
        if pid == 0:
            try:
                spinner(cpu, spin_ms / 1e3, period_ms / 1e3, until)
            except PermissionError:
                print("host-stalls: SCHED_FIFO needs root", file=sys.stderr)
                os._exit(1)
            os._exit(0)
        children.append(pid)
    failed = sum(os.waitpid(pid, 0)[1] != 0 for pid in children)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
