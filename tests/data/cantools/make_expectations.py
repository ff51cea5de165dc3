#!/usr/bin/env python3
"""Expected decodes of CAN frames made with python-cantools, an independent DBC decoder.

canav's test `tests/dbc_cantools.rs` decodes the same frames and must agree on every signal
value. This script was run once and its output committed; re-run it only to extend coverage:

    pip install cantools==45.1.0
    python3 tests/data/cantools/make_expectations.py          # from the crate root

What it writes (next to this script):
  <dbc stem>.jsonl   one line per frame: {"id": 464, "ext": false, "data": "00A1...",
                     "signals": {"NAME": value, ...}}  or, where cantools refuses the frame,
                     {"id": ..., "ext": ..., "data": ..., "error": "<cantools message>"}.
                     Values are cantools' decode(decode_choices=False, scaling=True). Non-finite
                     floats are written as the strings "NaN", "Infinity", "-Infinity".
  honda_real_stats.json  per-signal aggregates (count, min, max, sum, in log order) of the
                     real Honda Civic drive in ../shared/fixtures/can/ (that log is GPL-3, so
                     only these statistics are committed, never its frames). The test recomputes
                     them from the log when the log is present.
  meta.json          seed, cantools version, counts.

Frames (deterministic: random.Random(SEED)):
  - for every message of every DBC below: RANDOM_PER_MESSAGE frames of uniformly random bytes
    of the message's length, plus the patterns all-0x00, all-0xFF, 0x55.., 0xAA.., and one
    frame per byte with only that byte's MSB set (sign bits of Motorola signals);
  - multiplexed messages: random frames whose multiplexer selects no defined page are redrawn
    (cantools rejects them), except MUX_BAD_PAGE_FRAMES frames kept on purpose with cantools'
    error: canav decodes those to the plain signals only, and the test checks exactly that;
  - TRUNCATED_PER_DBC frames one byte shorter than their message: cantools and canav both
    refuse them;
  - messages cantools cannot decode at all (honda LKAS_HUD declares SET_ME_X41 and BOH on the
    same bits; cantools' bitstruct fails with "unpacking failed") are left out and listed in
    meta.json under "cantools_cannot_decode".

DBC files and the corrections cantools needs (canav's parser, can-dbc, accepts them as is):
  - honda_civic_hatchback_ex_2017_can_generated.dbc has `CM_ SG_ 304 "..."` comments without a
    signal name; cantools fails on the syntax, so they are rewritten as message comments
    (`CM_ BO_ 304 "..."`). Comments do not change decoding. It also declares standard ids above
    0x7FF (LKAS_HUD_A = 13274), which cantools refuses; such messages cannot appear on a bus and
    are removed from cantools' copy. All files are loaded with strict=False (that only skips
    cantools' overlap/fit consistency checks, not decoding).
"""

import json
import math
import random
import re
import sys
from pathlib import Path

import cantools
from cantools.database.errors import DecodeError

SEED = 20261214
RANDOM_PER_MESSAGE = 12
MUX_BAD_PAGE_FRAMES = 3
TRUNCATED_PER_DBC = 5

HERE = Path(__file__).resolve().parent
CRATE = HERE.parent.parent.parent
OPENDBC = CRATE / "tests" / "data" / "opendbc"

DBCS = [
    OPENDBC / "toyota_rav4_2017_pt_generated.dbc",
    OPENDBC / "toyota_adas.dbc",
    OPENDBC / "honda_civic_hatchback_ex_2017_can_generated.dbc",
    OPENDBC / "hyundai_2015_ccan.dbc",  # multiplexed (LV_GSL_MAP, MUL_CODE), signed
    OPENDBC / "ESR.dbc",  # Delphi radar, Motorola, signed
    OPENDBC / "ford_fusion_2018_adas.dbc",
    HERE / "canav_test.dbc",  # IEEE float/double, mux, 29-bit ids, 3- and 64-byte messages
]

FIXES = [
    # (pattern, replacement): cantools-only syntax repairs, see the docstring.
    (re.compile(r'^CM_ SG_ (\d+) "', re.M), r'CM_ BO_ \1 "'),
    # Value tables are not compared (decode_choices=False), and cantools refuses VAL_ lines
    # naming signals that do not exist (honda: VAL_ 545 ECON_ON_2).
    (re.compile(r"^VAL_ \d+ .*$", re.M), ""),
]


def drop_unreachable_messages(text):
    """Removes `BO_` blocks whose standard id exceeds 11 bits (cantools refuses them even with
    strict=False; no bus frame can carry them, so no expectation is lost)."""
    out, skipping = [], False
    for line in text.splitlines(keepends=True):
        m = re.match(r"BO_ (\d+) ", line)
        if m:
            raw = int(m.group(1))
            skipping = raw < 0x80000000 and raw > 0x7FF
        elif skipping and not line.strip().startswith("SG_"):
            skipping = False
        if not skipping:
            out.append(line)
    return "".join(out)


def load(path):
    text = drop_unreachable_messages(path.read_text())
    for pat, rep in FIXES:
        text = pat.sub(rep, text)
    return cantools.database.load_string(text, database_format="dbc", strict=False)


def jsonable(v):
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    # Integers stay integers in JSON (exact), others use repr (shortest round-trip).
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def record(msg, data):
    rec = {"id": msg.frame_id, "ext": msg.is_extended_frame, "data": data.hex().upper()}
    try:
        vals = msg.decode(data, decode_choices=False, scaling=True)
    except DecodeError as e:
        rec["error"] = str(e)
        return rec, 0
    rec["signals"] = {k: jsonable(v) for k, v in vals.items()}
    return rec, len(vals)


def frames_for(msg, rng):
    n = msg.length
    out = [bytes(n), bytes([0xFF] * n), bytes([0x55] * n), bytes([0xAA] * n)]
    out += [bytes(0x80 if i == k else 0 for i in range(n)) for k in range(n)]
    bad_pages = 0
    for _ in range(RANDOM_PER_MESSAGE):
        for _attempt in range(200):
            data = rng.randbytes(n)
            if not msg.is_multiplexed():
                break
            try:
                msg.decode(data, decode_choices=False)
                break
            except DecodeError:
                if bad_pages < MUX_BAD_PAGE_FRAMES:
                    bad_pages += 1
                    break
        out.append(data)
    return out


def honda_stats():
    import os

    candidates = [os.environ.get("CANAV_SHARED"), str(CRATE / ".." / "shared"), "/work/shared"]
    log = None
    for c in candidates:
        if c and (Path(c) / "fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log").is_file():
            log = Path(c) / "fixtures/can/honda_civic_2019_typer_turnonanddrive.candump.log"
            break
    if log is None:
        print("Honda log not found; honda_real_stats.json not written", file=sys.stderr)
        return None
    db = load(OPENDBC / "honda_civic_hatchback_ex_2017_can_generated.dbc")
    by_id = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    stats = {}
    frames = decoded = errors = 0
    line_re = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)$")
    for line in log.read_text().splitlines():
        m = line_re.match(line.strip())
        if not m:
            continue
        frames += 1
        ext = len(m.group(3)) == 8
        msg = by_id.get((int(m.group(3), 16), ext))
        if msg is None:
            continue
        data = bytes.fromhex(m.group(4))
        try:
            vals = msg.decode(data, decode_choices=False, scaling=True)
        except DecodeError:
            errors += 1
            continue
        decoded += 1
        for k, v in vals.items():
            s = stats.setdefault(f"{msg.name}.{k}", {"n": 0, "min": math.inf, "max": -math.inf, "sum": 0.0})
            v = float(v)
            s["n"] += 1
            s["min"] = min(s["min"], v)
            s["max"] = max(s["max"], v)
            s["sum"] += v
    return {"log": log.name, "frames": frames, "decoded": decoded, "errors": errors, "signals": stats}


def main():
    rng = random.Random(SEED)
    meta = {"seed": SEED, "cantools": cantools.__version__, "files": {}}
    total_values = 0
    for path in DBCS:
        db = load(path)
        lines = []
        values = 0
        msgs = sorted(db.messages, key=lambda m: (m.is_extended_frame, m.frame_id))
        for msg in msgs:
            recs = [record(msg, data) for data in frames_for(msg, rng)]
            if any("unpacking failed" in r.get("error", "") for r, _ in recs):
                meta.setdefault("cantools_cannot_decode", []).append(f"{path.name}:{msg.name}")
                continue
            for rec, n in recs:
                lines.append(rec)
                values += n
        for msg in rng.sample(msgs, min(TRUNCATED_PER_DBC, len(msgs))):
            if f"{path.name}:{msg.name}" in meta.get("cantools_cannot_decode", []):
                continue
            if msg.length > 0:
                rec, _ = record(msg, rng.randbytes(msg.length - 1))
                lines.append(rec)
        out = HERE / (path.stem + ".jsonl")
        with out.open("w") as f:
            for rec in lines:
                f.write(json.dumps(rec, separators=(",", ":")) + "\n")
        meta["files"][path.name] = {"frames": len(lines), "values": values}
        total_values += values
        print(f"{path.name}: {len(lines)} frames, {values} values")
    meta["total_values"] = total_values
    stats = honda_stats()
    if stats is not None:
        (HERE / "honda_real_stats.json").write_text(json.dumps(stats, indent=0, sort_keys=True) + "\n")
        meta["honda_real_frames_decoded"] = stats["decoded"]
        print(f"honda real log: {stats['decoded']} frames decoded, {len(stats['signals'])} signals")
    (HERE / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    print(f"total {total_values} values")


if __name__ == "__main__":
    main()
