#!/usr/bin/env python3
"""What a user without canav would run: python-cantools decoding a candump -L log to the same
JSONL / CSV as `canav dbc decode` (see `canav dbc decode --help` for the formats).

    cantools_decode.py DBC LOG --format jsonl|csv [--bus can0] > OUT

Written to be fast in Python (one pass, precompiled regex-free split, one write per line,
cantools' own frame-id lookup), so that the comparison in bench/compare.sh is fair. Frames
whose id the DBC does not define, or that cantools refuses, are skipped and counted on stderr.
Non-finite values are null in JSONL, as canav writes them.
"""

import argparse
import json
import math
import sys

import cantools


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dbc")
    ap.add_argument("log")
    ap.add_argument("--format", choices=["jsonl", "csv"], default="jsonl")
    ap.add_argument("--bus")
    a = ap.parse_args()
    db = cantools.database.load_file(a.dbc, strict=False)
    by_id = {}
    for m in db.messages:
        by_id[(m.frame_id, m.is_extended_frame)] = m
    out = sys.stdout
    write = out.write
    csv = a.format == "csv"
    if csv:
        write("t,bus,id,message,signals\n")
    dumps = json.dumps
    isfinite = math.isfinite
    n = decoded = unknown = refused = 0
    with open(a.log, "rb") as f:
        for raw in f:
            parts = raw.split()
            if len(parts) < 3 or not parts[0].startswith(b"("):
                continue
            n += 1
            bus = parts[1].decode()
            if a.bus is not None and bus != a.bus:
                continue
            ident, _, data = parts[2].partition(b"#")
            ext = len(ident) == 8
            m = by_id.get((int(ident, 16), ext))
            if m is None:
                unknown += 1
                continue
            try:
                values = m.decode(bytes.fromhex(data.decode()), decode_choices=False)
            except Exception:
                refused += 1
                continue
            decoded += 1
            t = parts[0][1:-1].decode()
            if csv:
                fields = ",".join(f"{k}={float(v)!r}" for k, v in values.items())
                ids = ident.decode()
                write(f"{t},{bus},{ids},{m.name},{fields}\n")
            else:
                sig = {k: (float(v) if isfinite(v) else None) for k, v in values.items()}
                write(dumps({"t": float(t), "bus": bus, "id": m.frame_id, "message": m.name,
                             "signals": sig}, separators=(",", ":")))
                write("\n")
    print(f"cantools: {n} frames, {decoded} decoded, {unknown} unknown id, {refused} refused",
          file=sys.stderr)


if __name__ == "__main__":
    main()
