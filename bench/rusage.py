#!/usr/bin/env python3
"""Runs a command and writes its resource use to a file, like `/usr/bin/time -f "%U %S %e %M"`
but to the microsecond: GNU time prints CPU seconds with two decimals, and at 0.1 s a 10 ms
step is the whole difference a speed-up makes (bench/compare.sh, section (a)).

usage: rusage.py OUT_FILE COMMAND [ARG...]
OUT_FILE gets "user_s sys_s wall_s maxrss_KiB" of that one child (os.wait4, not the
cumulative RUSAGE_CHILDREN); stdin, stdout and stderr are the command's. Exits with its code.
"""
import os
import subprocess
import sys
import time


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out, cmd = sys.argv[1], sys.argv[2:]
    t0 = time.monotonic()
    child = subprocess.Popen(cmd)
    _, status, ru = os.wait4(child.pid, 0)
    wall = time.monotonic() - t0
    # Popen must not wait for the child again (it is reaped).
    child.returncode = os.waitstatus_to_exitcode(status)
    with open(out, "w") as f:
        f.write(f"{ru.ru_utime:.6f} {ru.ru_stime:.6f} {wall:.6f} {ru.ru_maxrss}\n")
    return child.returncode


if __name__ == "__main__":
    sys.exit(main())
