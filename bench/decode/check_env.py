#!/usr/bin/env python3
"""Checks that the bench venv is the cantools a fair comparison needs, and describes it.

    check_env.py REQUIREMENTS DBC [--base PYTHON]

Fails (exit 1, reason on stderr) unless every package pinned in REQUIREMENTS is installed at
its version, bitstruct's C extension (`bitstruct.c`) imports, and cantools compiled every
message of DBC with it (cantools silently falls back to pure-Python bitstruct when
`bitstruct.c` is missing or refuses a format, which makes decoding slower); with --base, also
unless the venv was made from the interpreter PYTHON. On success prints one line for the
benchmark table: interpreter, cantools and bitstruct versions.
"""

import argparse
import os
import sys
from importlib import metadata


def fail(msg):
    print(f"check_env.py: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("requirements")
    ap.add_argument("dbc")
    ap.add_argument("--base")
    a = ap.parse_args()
    base = os.path.realpath(getattr(sys, "_base_executable", sys.executable))
    if a.base is not None and base != os.path.realpath(a.base):
        fail(f"venv made from {base}, not {os.path.realpath(a.base)}")
    with open(a.requirements) as f:
        for line in f:
            line = line.split("#")[0].strip()
            if not line:
                continue
            name, _, want = line.partition("==")
            try:
                have = metadata.version(name)
            except metadata.PackageNotFoundError:
                fail(f"{name} is not installed")
            if have != want:
                fail(f"{name} {have} installed, {want} pinned")
    try:
        import bitstruct.c  # noqa: F401
    except ImportError as e:
        fail(f"bitstruct's C extension does not import: {e}")
    import bitstruct
    import cantools

    db = cantools.database.load_file(a.dbc, strict=False)
    slow = []
    for m in db.messages:
        formats = m._codecs["formats"]
        for f in (formats.big_endian, formats.little_endian):
            if type(f).__module__ != "bitstruct.c":
                slow.append(m.name)
    if slow:
        fail(f"cantools uses pure-Python bitstruct for {len(slow)} formats ({slow[0]}, ...)")
    # A statically linked interpreter (as Debian builds it, with PGO and LTO) runs cantools
    # about 1.5x faster than one on a shared libpython without PGO (pyenv's build).
    with open("/proc/self/maps") as maps:
        shared = "libpython" in maps.read()
    link = "shared libpython" if shared else "static"
    print(f"python {sys.version.split()[0]} ({base}, {link}), cantools {cantools.__version__}, "
          f"bitstruct {bitstruct.__version__} with its C extension")


if __name__ == "__main__":
    main()
