#!/usr/bin/env python3
"""Writes a candump -L log repeated N times, each copy shifted in time by the log's span plus
one second, so the result is one longer, time-ordered log (integer microseconds, no rounding).

    repeat_log.py LOG N > OUT
"""

import sys


def main():
    path, n = sys.argv[1], int(sys.argv[2])
    lines = open(path, "rb").read().splitlines()
    stamps = []
    for line in lines:
        ts = line.split(b")", 1)[0][1:]
        s, _, us = ts.partition(b".")
        stamps.append(int(s) * 1_000_000 + int(us.ljust(6, b"0")[:6]))
    span = max(stamps) - min(stamps) + 1_000_000
    out = sys.stdout.buffer
    for k in range(n):
        for line, t in zip(lines, stamps):
            t += k * span
            rest = line.split(b")", 1)[1]
            out.write(b"(%d.%06d)%s\n" % (t // 1_000_000, t % 1_000_000, rest))


if __name__ == "__main__":
    main()
