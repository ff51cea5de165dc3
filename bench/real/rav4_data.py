"""Readers for the real RAV4 drive (comma2k19) that share no code with canav: a minimal DBC signal
decoder (reads the SG_ lines of the opendbc files), candump -L, NMEA GGA/RMC and truth.csv.

Standard library only, so the baselines and the measured car parameters are an independent
check of canav's own decoders.
"""
import math
import os
import re

T0 = 1533226488.193115  # first truth row (the fixture's README)

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def shared_dir():
    """The fixture folder: $CANAV_SHARED, <repo>/../shared, then /work/shared."""
    rel = "fixtures/real/rav4_comma2k19"
    here = os.path.dirname(os.path.abspath(__file__))
    cands = []
    if os.environ.get("CANAV_SHARED"):
        cands.append(os.path.join(os.environ["CANAV_SHARED"], rel))
    cands += [os.path.join(here, "../../../shared", rel), os.path.join("/work/shared", rel)]
    for c in cands:
        if os.path.exists(os.path.join(c, "truth.csv")):
            return os.path.normpath(c)
    return None


class Signal:
    def __init__(self, name, start, size, little, signed, factor, offset):
        self.name, self.start, self.size = name, start, size
        self.little, self.signed, self.factor, self.offset = little, signed, factor, offset

    def decode(self, data):
        if self.little:
            raw = int.from_bytes(data, "little")
            v = (raw >> self.start) & ((1 << self.size) - 1)
        else:
            # Motorola: start bit is the MSB in the DBC's sawtooth numbering.
            raw = int.from_bytes(data, "big")
            byte, bit = divmod(self.start, 8)
            msb_pos = byte * 8 + (7 - bit)  # position counted from the first transmitted bit
            lsb_pos = msb_pos + self.size - 1
            shift = len(data) * 8 - 1 - lsb_pos
            v = (raw >> shift) & ((1 << self.size) - 1)
        if self.signed and v >= 1 << (self.size - 1):
            v -= 1 << self.size
        return v * self.factor + self.offset


SG_RE = re.compile(r"^\s*SG_\s+(\w+)\s*:\s*(\d+)\|(\d+)@([01])([+-])\s*\(([^,]+),([^)]+)\)")


def load_dbc(path):
    """{frame id: {signal name: Signal}}."""
    msgs, cur = {}, None
    with open(path) as f:
        for line in f:
            if line.startswith("BO_ "):
                parts = line.split()
                cur = int(parts[1]) & 0x1FFFFFFF
                msgs[cur] = {}
            elif cur is not None and (m := SG_RE.match(line)):
                name, start, size, order, sign, fac, off = m.groups()
                msgs[cur][name] = Signal(name, int(start), int(size), order == "1", sign == "-", float(fac), float(off))
            elif not line.strip():
                cur = None
    return msgs


def read_candump(path):
    """[(t, bus, id, bytes)] of a candump -L log."""
    out = []
    with open(path) as f:
        for line in f:
            p = line.split()
            if len(p) < 3:
                continue
            t = float(p[0].strip("()"))
            ident, _, payload = p[2].partition("#")
            out.append((t, p[1], int(ident, 16), bytes.fromhex(payload)))
    return out


def signals(frames, dbc, bus, msg_id, names):
    """{name: [(t, value)]} for one message."""
    sigs = [dbc[msg_id][n] for n in names]
    res = {n: [] for n in names}
    for t, b, i, d in frames:
        if b == bus and i == msg_id:
            for n, s in zip(names, sigs):
                res[n].append((t, s.decode(d)))
    return res


def _nmea_deg(v, hemi):
    if not v:
        return None
    dot = v.index(".")
    deg = float(v[: dot - 2]) + float(v[dot - 2:]) / 60.0
    return -deg if hemi in ("S", "W") else deg


def read_nmea(path):
    """[(t_gnss_unix, lat, lon, h_ellipsoidal, speed_mps, course_deg)] from GGA + RMC (the date
    from RMC)."""
    import calendar
    gga, rmc, day = [], {}, None
    with open(path) as f:
        for line in f:
            body = line.strip().split("*")[0].lstrip("$")
            p = body.split(",")
            if len(p) < 10 or not p[1] or not (p[0].endswith("GGA") or p[0].endswith("RMC")):
                continue
            sod = int(p[1][:2]) * 3600 + int(p[1][2:4]) * 60 + float(p[1][4:])
            if p[0].endswith("GGA") and p[6] not in ("", "0"):
                h = float(p[9]) + (float(p[11]) if p[11] else 0.0)
                gga.append((sod, _nmea_deg(p[2], p[3]), _nmea_deg(p[4], p[5]), h))
            elif p[0].endswith("RMC") and p[2] == "A":
                d = p[9]
                day = calendar.timegm((2000 + int(d[4:6]), int(d[2:4]), int(d[0:2]), 0, 0, 0))
                rmc[round(sod, 3)] = (day, float(p[7]) * 0.514444, float(p[8]) if p[8] else None)
    out = []
    for sod, lat, lon, h in gga:
        dd, sp, co = rmc.get(round(sod, 3), (day, None, None))
        if dd is None:
            continue
        out.append((round(dd + sod, 3), lat, lon, h, sp, co))
    return out


def read_truth(path):
    """[(t, lat, lon, h, speed)]: the real truth's `speed_mps`, else |(vel_e, vel_n)|."""
    rows = []
    with open(path) as f:
        head = next(f).strip().split(",")
        ix = {n: i for i, n in enumerate(head)}
        for line in f:
            p = line.strip().split(",")
            if len(p) < len(head):
                continue
            v = [float(x) for x in p]
            sp = v[ix["speed_mps"]] if "speed_mps" in ix else math.hypot(v[ix["vel_e_mps"]], v[ix["vel_n_mps"]])
            rows.append((v[ix["t_unix"]], v[ix["lat_deg"]], v[ix["lon_deg"]], v[ix["height_m"]], sp))
    return rows


class Local:
    """Local east/north metres around a reference latitude/longitude (flat-Earth over a few km)."""

    def __init__(self, lat0, lon0):
        self.lat0, self.lon0 = lat0, lon0
        s = math.sin(math.radians(lat0))
        w = math.sqrt(1 - WGS84_E2 * s * s)
        self.rn = WGS84_A / w
        self.rm = WGS84_A * (1 - WGS84_E2) / w ** 3
        self.cl = math.cos(math.radians(lat0))

    def en(self, lat, lon):
        return (math.radians(lon - self.lon0) * self.rn * self.cl, math.radians(lat - self.lat0) * self.rm)


def interp(ts, vs, t):
    """Linear interpolation of a sorted series; None outside."""
    import bisect
    i = bisect.bisect_right(ts, t)
    if i == 0 or i >= len(ts):
        return None
    t0, t1 = ts[i - 1], ts[i]
    a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    v0, v1 = vs[i - 1], vs[i]
    if isinstance(v0, tuple):
        return tuple(x + a * (y - x) for x, y in zip(v0, v1))
    return v0 + a * (v1 - v0)


def track_heading(ts, en, t, half_s=0.25):
    """Heading of a local east/north track at t, rad clockwise from north: the direction of the
    chord from t - half_s to t + half_s (interpolated); None outside the track."""
    a, b = interp(ts, en, t - half_s), interp(ts, en, t + half_s)
    if a is None or b is None:
        return None
    return math.atan2(b[0] - a[0], b[1] - a[1])
