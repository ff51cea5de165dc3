#!/usr/bin/env python3
"""Checks that two decodes of the same log agree: same frames in the same order, same message,
the same signals, and every value equal as a float (bit for bit; NaN equals NaN).

    same_values.py jsonl|csv CANAV_OUT CANTOOLS_OUT

Prints `equal: N frames, M values` and exits 0, or prints the first differences and exits 1.
Timestamps are compared to the microsecond (both print the log's 6 decimals).
"""

import json
import math
import sys


def jsonl_rows(path):
    with open(path) as f:
        for line in f:
            o = json.loads(line)
            sig = [(k, math.nan if v is None else float(v)) for k, v in o["signals"].items()]
            yield (round(o["t"] * 1e6), o["bus"], int(o["id"]), o["message"], sig)


def csv_rows(path):
    with open(path) as f:
        header = f.readline().strip()
        assert header == "t,bus,id,message,signals", f"{path}: header {header!r}"
        for line in f:
            parts = line.rstrip("\n").split(",")
            sig = []
            for p in parts[4:]:
                k, _, v = p.partition("=")
                sig.append((k, float(v)))
            yield (round(float(parts[0]) * 1e6), parts[1], int(parts[2], 16), parts[3], sig)


def same(a, b):
    return a == b or (math.isnan(a) and math.isnan(b))


def main():
    fmt, pa, pb = sys.argv[1:4]
    rows = jsonl_rows if fmt == "jsonl" else csv_rows
    n = values = 0
    diffs = []
    ra, rb = rows(pa), rows(pb)
    while True:
        a, b = next(ra, None), next(rb, None)
        if a is None and b is None:
            break
        n += 1
        if a is None or b is None:
            diffs.append(f"frame {n}: only in {'the first' if b is None else 'the second'} file")
            break
        if a[:4] != b[:4]:
            diffs.append(f"frame {n}: {a[:4]} vs {b[:4]}")
        elif sorted(k for k, _ in a[4]) != sorted(k for k, _ in b[4]):
            diffs.append(f"frame {n} {a[3]}: signals {[k for k, _ in a[4]]} vs {[k for k, _ in b[4]]}")
        else:
            vb = dict(b[4])
            for k, v in a[4]:
                values += 1
                if not same(v, vb[k]):
                    diffs.append(f"frame {n} {a[3]}.{k}: {v!r} vs {vb[k]!r}")
        if len(diffs) >= 10:
            break
    if diffs:
        print("DIFFERENT:", *diffs, sep="\n  ")
        sys.exit(1)
    print(f"equal: {n} frames, {values} values")


if __name__ == "__main__":
    main()
