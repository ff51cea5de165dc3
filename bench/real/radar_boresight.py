"""Apparent radar boresight of the real RAV4 drive against comma's reference trajectory, per
stretch of the drive and per side of the road (issue 9 diagnosis; no canav code).

A world-fixed object seen by a radar that looks `a` left of the car's axis appears in the radar
frame rotated by -a; put back into the world with the reference pose and the boresight a, its
positions scatter least for the true a. The tracks are the drive's TRACK_A slots (can1, VALID,
LONG_DIST < 255 m), cut at NEW_TRACK, gaps > 0.3 s and jumps > 3 m; a track is world-fixed when its
world positions (boresight 0) scatter less than 1 m and it is followed over more than 8 m of
range with at least 10 samples. The pose is the reference position and the heading of its track
(positions 0.25 s either side); the radar sits 3.5 m ahead of the reference point (the profile).
The boresight is the grid value (0.05 deg steps) of least scatter, fitted over each group, and
then per track for the tracks followed over at least 30 m of range (their spread is the radar's
per-track bearing bias plus the fit's own noise).

Whether a track carries a bias of its own is then tested where the landmark tracker would see
it: over each fixed track's life within 5..120 m (the tracker's range window), the heading change
the landmark fit would read (the world point's drift across the reference heading over the mean
distance) is compared with the reference's. A bias beta gives an error g*beta, g = range closed /
mean distance, whereas the position noise at the two ends does not grow with g; the variance is
fitted as a + b g^2 (least squares on the squared errors), sqrt(b) the bias's sd, with a bootstrap
over tracks (fixed seed) for its 90 % interval.

Usage: python3 bench/real/radar_boresight.py [--dir DIR]   (standard library only; finds the
fixture like bench/real/measure.py; `--dir` takes a `canav sim --car toyota_rav4_2017` folder
instead, e.g. the simulated twin, so that its radar is measured the same way)
"""
import argparse
import collections
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import rav4_data as R  # noqa: E402

MOUNT_FORWARD_M = 3.5


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", help="drive folder (default: the real RAV4 fixture)")
    a = ap.parse_args()
    if a.dir:
        d, log = a.dir, "can.candump.log"
    else:
        d, log = R.shared_dir(), "rav4.candump.log"
    if d is None:
        print("SKIPPED: real RAV4 fixture not found (set CANAV_SHARED)", file=sys.stderr)
        return 2
    here = os.path.dirname(os.path.abspath(__file__))
    dbc_path = os.path.join(here, "../../dbc/opendbc/toyota_adas.dbc")
    dbc = R.load_dbc(dbc_path)
    name2id = {}
    with open(dbc_path) as f:
        for line in f:
            if line.startswith("BO_ "):
                p = line.split()
                name2id[p[2].rstrip(":")] = int(p[1])
    frames = [f for f in R.read_candump(os.path.join(d, log)) if f[1] == "can1"]
    truth = R.read_truth(os.path.join(d, "truth.csv"))
    loc = R.Local(truth[0][1], truth[0][2])
    ts = [r[0] for r in truth]
    en = [loc.en(r[1], r[2]) for r in truth]

    def pose(t):
        p, h = R.interp(ts, en, t), R.track_heading(ts, en, t)
        if p is None or h is None:
            return None
        return p, h

    def world(t, fwd, left, a):
        ps = pose(t)
        if ps is None:
            return None
        (e, n), h = ps
        fb = fwd * math.cos(a) - left * math.sin(a)
        lb = fwd * math.sin(a) + left * math.cos(a)
        rb = -lb
        return e + fb * math.sin(h) + rb * math.cos(h), n + fb * math.cos(h) - rb * math.sin(h)

    tracks = []
    for i in range(16):
        sg = dbc[name2id[f"TRACK_A_{i}"]]
        cur = []
        for t, _, m, data in frames:
            if m != name2id[f"TRACK_A_{i}"]:
                continue
            x, y = sg["LONG_DIST"].decode(data), sg["LAT_DIST"].decode(data)
            if x >= 255 or not sg["VALID"].decode(data):
                continue
            # radar frame: forward from the reference point, left positive (LAT_DIST is right).
            s = (t, x + MOUNT_FORWARD_M, -y, x)
            w = world(t, s[1], s[2], 0.0)
            if w is None:
                continue
            if cur and (sg["NEW_TRACK"].decode(data) == 1 or t - cur[-1][0] > 0.3
                        or math.dist(w, world(*cur[-1][:3], 0.0)) > 3.0):
                tracks.append(cur)
                cur = []
            cur.append(s)
        if cur:
            tracks.append(cur)

    def scatter(trs, a):
        tot, n = 0.0, 0
        for tr in trs:
            pts = [w for w in (world(t, f, l, a) for t, f, l, _ in tr) if w is not None]
            me = sum(p[0] for p in pts) / len(pts)
            mn = sum(p[1] for p in pts) / len(pts)
            tot += sum((p[0] - me) ** 2 + (p[1] - mn) ** 2 for p in pts)
            n += len(pts)
        return tot / max(n, 1)

    fixed = [tr for tr in tracks if len(tr) >= 10 and tr[0][3] - tr[-1][3] > 8.0
             and scatter([tr], 0.0) < 1.0]
    t0 = R.T0
    groups = collections.OrderedDict([
        ("whole drive", fixed),
        ("t0+0..30 s", [tr for tr in fixed if tr[0][0] - t0 < 30]),
        ("t0+30..60 s", [tr for tr in fixed if tr[0][0] - t0 >= 30]),
        ("left of the road", [tr for tr in fixed if tr[0][2] > 0]),
        ("right of the road", [tr for tr in fixed if tr[0][2] < 0]),
    ])
    print("| tracks | world-fixed tracks | samples | apparent boresight, deg left |")
    print("|---|---|---|---|")
    for name, trs in groups.items():
        if not trs:
            continue
        best = min((scatter(trs, math.radians(k * 0.05)), k * 0.05) for k in range(-40, 41))
        print(f"| {name} | {len(trs)} | {sum(len(tr) for tr in trs)} | {best[1]:+.2f} |")
    # Per track (followed over >= 30 m of range, so that the fit is not the lateral noise's).
    per = []
    for tr in fixed:
        if tr[0][3] - tr[-1][3] >= 30.0:
            best = min((scatter([tr], math.radians(k * 0.05)), k * 0.05) for k in range(-60, 61))
            per.append(best[1])
    # Whole-track heading-change errors inside the landmark tracker's range window.
    errs = []
    for tr in fixed:
        pts = [p for p in tr if 5.0 <= p[3] <= 120.0]
        if len(pts) < 5:
            continue
        a, b = pts[0], pts[-1]
        wa, wb = world(a[0], a[1], a[2], 0.0), world(b[0], b[1], b[2], 0.0)
        ps = pose(0.5 * (a[0] + b[0]))
        if wa is None or wb is None or ps is None:
            continue
        h = ps[1]
        drift = (wb[0] - wa[0]) * math.cos(h) - (wb[1] - wa[1]) * math.sin(h)
        xbar = 0.5 * (a[1] + b[1])
        errs.append((math.degrees(drift / xbar), (a[3] - b[3]) / xbar))

    def fit_ab(sample):
        xs = [g * g for _, g in sample]
        ys = [e * e for e, _ in sample]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        sxx = sum((x - mx) ** 2 for x in xs)
        bb = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else 0.0
        return my - bb * mx, bb

    if len(errs) > 3:
        import random
        rng = random.Random(1)
        a_fit, b_fit = fit_ab(errs)
        boot = sorted(fit_ab([rng.choice(errs) for _ in errs])[1] for _ in range(2000))

        def sd(v):
            return math.copysign(math.sqrt(abs(v)), v)

        print(f"\nheading change over each track's life (5..120 m, {len(errs)} tracks): variance "
              f"{sd(a_fit):.2f}^2 + ({sd(b_fit):.2f} g)^2 deg^2; per-track bias sd {sd(b_fit):+.2f} deg, "
              f"90 % interval {sd(boot[100]):+.2f} .. {sd(boot[1900]):+.2f} deg (negative: variance < 0)")
    if len(per) > 1:
        m = sum(per) / len(per)
        sd = math.sqrt(sum((a - m) ** 2 for a in per) / (len(per) - 1))
        print(f"\nper track (>= 30 m of range, {len(per)} tracks): mean {m:+.2f} deg, "
              f"sd {sd:.2f} deg; " + " ".join(f"{a:+.2f}" for a in per))
    return 0


if __name__ == "__main__":
    sys.exit(main())
