#!/usr/bin/env python3
"""Baselines on the real RAV4 drive that need no canav code: the raw u-blox fixes against
comma's reference (as stamped and after the clock shift that fits them best), and naive
wheel-speed + yaw-rate dead reckoning through 30 s GNSS outages.

Dead reckoning: heading and position integrated from the mean wheel speed (times a fitted
scale) and the yaw rate (minus a fitted bias), two variants:
- `naive_dr`: the five unknowns — start east/north, start heading, odometer scale, yaw-rate
  bias — fitted by Gauss-Newton to the GNSS fixes of the `FIT_S` seconds before each outage
  (fewer when the drive has not lasted that long);
- `simple_dr`: scale = GNSS speed / wheel speed and bias = mean yaw rate − GNSS course rate
  over the same window, started from the last fix and its RMC course (sensitive to that one
  course value; also with the yaw bias of the whole drive).
Each track is propagated through the outage and compared with the truth at every truth epoch.

Usage: bench/real/baselines.py [--dir SIM_DIR] [--json OUT] [--shift S] (S: GNSS-to-logger shift in seconds;
default: the best shift found on the drive)
"""
import argparse
import json
import math
import os
import statistics as st
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import rav4_data as r  # noqa: E402

FIT_S = 25.0
OUTAGE_S = 30.0
OUTAGE_STARTS = (15.0, 20.0, 25.0)
GNSS_WINDOW = (5.0, 55.0)  # the "GNSS throughout" span, s after t0


def load(d=None):
    """The real drive, or a simulated one (`canav sim --car toyota_rav4_2017`) in `d`."""
    files = ("can.candump.log", "gnss.nmea", "truth.csv")
    if d is None:
        d = r.shared_dir()
        files = ("rav4.candump.log", "rav4.nmea", "truth.csv")
        if d is None:
            raise SystemExit("SKIPPED: shared/fixtures/real/rav4_comma2k19 not found (set CANAV_SHARED)")
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../..")
    pt = r.load_dbc(os.path.join(root, "dbc/opendbc/toyota_rav4_2017_pt_generated.dbc"))
    frames = r.read_candump(os.path.join(d, files[0]))
    truth = r.read_truth(os.path.join(d, files[2]))
    fixes = r.read_nmea(os.path.join(d, files[1]))
    yaw = r.signals(frames, pt, "can0", 36, ["YAW_RATE"])["YAW_RATE"]
    names = ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"]
    ws = r.signals(frames, pt, "can0", 170, names)
    wheel = [(t, st.fmean(ws[n][k][1] for n in names) / 3.6) for k, (t, _) in enumerate(ws[names[0]])]
    return truth, fixes, yaw, wheel


class Drive:
    def __init__(self, d=None):
        self.truth, self.fixes, self.yaw, self.wheel = load(d)
        self.loc = r.Local(self.truth[0][1], self.truth[0][2])
        self.tt = [x[0] for x in self.truth]
        self.ten = [self.loc.en(x[1], x[2]) for x in self.truth]
        self.t0 = self.tt[0]

    def fix_errors(self, shift, lo, hi):
        """(t_logger, de, dn) of the fixes in [lo, hi) after adding `shift` to their stamps."""
        out = []
        for t, lat, lon, *_ in self.fixes:
            tl = t + shift
            if lo <= tl < hi:
                p = r.interp(self.tt, self.ten, tl)
                if p is not None:
                    q = self.loc.en(lat, lon)
                    out.append((tl, q[0] - p[0], q[1] - p[1]))
        return out

    def best_shift(self):
        lo, hi = self.t0 + GNSS_WINDOW[0], self.t0 + GNSS_WINDOW[1]
        best = min((rmse(self.fix_errors(s / 1000.0, lo, hi)), s / 1000.0) for s in range(-300, 301))
        return best[1]

    # --- dead reckoning ---------------------------------------------------------------------
    def inputs(self, a, b):
        """Merged (t, yaw_dps | None, v_mps | None) stream in [a, b)."""
        ev = [(t, v, None) for t, v in self.yaw if a <= t < b] + [(t, None, v) for t, v in self.wheel if a <= t < b]
        ev.sort(key=lambda e: e[0])
        return ev

    def propagate(self, params, ev, t_start, t_out):
        """Track from t_start: params = (e0, n0, psi0 [rad, azimuth], scale, bias_dps); returns
        positions at the sorted times t_out."""
        e, n, psi, scale, bias = params
        t = t_start
        w = v = None
        out = []
        k = 0
        for te, yw, vw in ev + [(float("inf"), None, None)]:
            while k < len(t_out) and t_out[k] <= te:
                dt = t_out[k] - t
                if v is not None and w is not None:
                    psi_m = psi - 0.5 * math.radians(w - bias) * dt
                    e += scale * v * dt * math.sin(psi_m)
                    n += scale * v * dt * math.cos(psi_m)
                    psi -= math.radians(w - bias) * dt
                t = t_out[k]
                out.append((e, n))
                k += 1
            if te == float("inf"):
                break
            dt = te - t
            if dt > 0 and v is not None and w is not None:
                psi_m = psi - 0.5 * math.radians(w - bias) * dt
                e += scale * v * dt * math.sin(psi_m)
                n += scale * v * dt * math.cos(psi_m)
                psi -= math.radians(w - bias) * dt
            t = te
            if yw is not None:
                w = yw
            if vw is not None:
                v = vw
        return out

    def naive_dr(self, start_s, shift, fit_s=FIT_S, dur_s=OUTAGE_S):
        """Errors (t, e2d) of naive DR through the outage [t0+start_s, +dur_s)."""
        t_a = max(self.t0 + start_s - fit_s, self.t0)
        t_b = self.t0 + start_s
        fit = [(tl, self.loc.en(lat, lon)) for t, lat, lon, *_ in self.fixes if t_a <= (tl := t + shift) < t_b]
        if len(fit) < 20:
            raise ValueError("too few fixes to fit")
        ev = self.inputs(t_a - 0.1, t_b + dur_s + 0.1)
        tf = [x[0] for x in fit]
        # Start guess: first fix, course from the first two seconds of fixes.
        (e0, n0), (e1, n1) = fit[0][1], fit[min(19, len(fit) - 1)][1]
        p = [e0, n0, math.atan2(e1 - e0, n1 - n0), 1.0, -0.4]
        steps = [0.01, 0.01, 1e-4, 1e-5, 1e-4]
        for _ in range(8):  # Gauss-Newton, numeric Jacobian
            base = self.propagate(p, ev, tf[0], tf)
            res = [c for (_, q), b in zip(fit, base) for c in (q[0] - b[0], q[1] - b[1])]
            cols = []
            for j in range(5):
                pj = list(p)
                pj[j] += steps[j]
                tr = self.propagate(pj, ev, tf[0], tf)
                cols.append([(c1 - c0) / steps[j] for b, t_ in zip(base, tr) for c0, c1 in ((b[0], t_[0]), (b[1], t_[1]))])
            A = [[sum(ci * cj for ci, cj in zip(cols[i], cols[j])) for j in range(5)] for i in range(5)]
            g = [sum(ci * ri for ci, ri in zip(cols[i], res)) for i in range(5)]
            dp = solve(A, g)
            p = [a + b for a, b in zip(p, dp)]
            if max(abs(x) for x in dp[:3]) < 1e-6:
                break
        t_eval = [t for t in self.tt if t_b <= t < t_b + dur_s]
        track = self.propagate(p, ev, tf[0], t_eval)
        errs = []
        for t, q in zip(t_eval, track):
            tru = r.interp(self.tt, self.ten, t)
            errs.append((t, math.hypot(q[0] - tru[0], q[1] - tru[1])))
        return errs, {"scale": p[3], "yaw_bias_dps": p[4], "fit_s": t_b - t_a, "fixes": len(fit)}


    def naive_dr_simple(self, start_s, shift, fit_s=FIT_S, dur_s=OUTAGE_S, whole_bias=None):
        """The simplest dead reckoning: odometer scale = GNSS speed / wheel speed and yaw bias =
        mean yaw rate − GNSS course rate (first to last course of the window), both over the
        fit window; start at the last fix with its RMC course. `whole_bias` replaces the fitted
        bias (deg/s)."""
        t_a = max(self.t0 + start_s - fit_s, self.t0)
        t_b = self.t0 + start_s
        win = [(t + shift, lat, lon, sp, co) for t, lat, lon, _, sp, co in self.fixes
               if t_a <= t + shift < t_b and sp is not None and co is not None]
        if len(win) < 20:
            raise ValueError("too few fixes to fit")
        wt = [t for t, _ in self.wheel]
        wv = [v for _, v in self.wheel]
        num = sum(f[3] for f in win)
        den = sum(r.interp(wt, wv, f[0]) or 0.0 for f in win)
        scale = num / den
        span = win[-1][0] - win[0][0]
        dcourse = (win[-1][4] - win[0][4] + 180.0) % 360.0 - 180.0
        yaw_mean = st.fmean(v for t, v in self.yaw if win[0][0] <= t < win[-1][0])
        bias = yaw_mean - (-dcourse / span) if whole_bias is None else whole_bias
        last = win[-1]
        e0, n0 = self.loc.en(last[1], last[2])
        p = [e0, n0, math.radians(last[4]), scale, bias]
        ev = self.inputs(last[0] - 0.1, t_b + dur_s + 0.1)
        t_eval = [t for t in self.tt if t_b <= t < t_b + dur_s]
        track = self.propagate(p, ev, last[0], t_eval)
        errs = []
        for t, q in zip(t_eval, track):
            tru = r.interp(self.tt, self.ten, t)
            errs.append((t, math.hypot(q[0] - tru[0], q[1] - tru[1])))
        return errs, {"scale": scale, "yaw_bias_dps": bias, "fit_s": t_b - t_a, "fixes": len(win)}

    def whole_drive_bias(self, shift):
        """Yaw bias over the whole drive: mean yaw rate − truth course rate."""
        az0 = math.atan2(self.ten[2][0] - self.ten[0][0], self.ten[2][1] - self.ten[0][1])
        az1 = math.atan2(self.ten[-1][0] - self.ten[-3][0], self.ten[-1][1] - self.ten[-3][1])
        d = math.degrees((az1 - az0 + math.pi) % (2 * math.pi) - math.pi)
        span = self.tt[-2] - self.tt[1]
        return st.fmean(v for t, v in self.yaw if self.tt[1] <= t < self.tt[-2]) + d / span


def solve(A, b):
    n = len(b)
    M = [list(A[i]) + [b[i]] for i in range(n)]
    for i in range(n):
        piv = max(range(i, n), key=lambda k: abs(M[k][i]))
        M[i], M[piv] = M[piv], M[i]
        for k in range(n):
            if k != i and M[i][i] != 0:
                f = M[k][i] / M[i][i]
                M[k] = [x - f * y for x, y in zip(M[k], M[i])]
    return [M[i][n] / M[i][i] if M[i][i] != 0 else 0.0 for i in range(n)]


def rmse(errs):
    return math.sqrt(st.fmean(x * x + y * y for _, x, y in errs)) if errs else float("nan")


def summary(e2d):
    v = [e for _, e in e2d]
    return {"rmse_2d_m": math.sqrt(st.fmean(x * x for x in v)), "max_2d_m": max(v), "end_2d_m": v[-1], "n": len(v)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--shift", type=float, help="GNSS-to-logger clock shift, s")
    ap.add_argument("--dir", help="a simulated drive folder instead of the real drive")
    a = ap.parse_args()
    d = Drive(a.dir)
    best = d.best_shift()
    shift = best if a.shift is None else a.shift
    lo, hi = d.t0 + GNSS_WINDOW[0], d.t0 + GNSS_WINDOW[1]
    res = {
        "drive": a.dir or "comma2k19 RAV4 Example_1 segment 40",
        "t0": d.t0,
        "raw_gnss": {
            "window_s": list(GNSS_WINDOW),
            "as_stamped_rmse_2d_m": rmse(d.fix_errors(0.0, lo, hi)),
            "best_shift_s": best,
            "shifted_rmse_2d_m": rmse(d.fix_errors(best, lo, hi)),
        },
        "naive_dr": [],
    }
    res["simple_dr"] = []
    res["whole_drive_yaw_bias_dps"] = d.whole_drive_bias(shift)
    for s in OUTAGE_STARTS:
        row = {"start_s": s, "duration_s": OUTAGE_S}
        simple = dict(row)
        for label, sh in (("clock_removed", shift), ("as_stamped", 0.0)):
            e, fit = d.naive_dr(s, sh)
            row[label] = summary(e) | {"fit": fit, "shift_s": sh}
            e, fit = d.naive_dr_simple(s, sh)
            simple[label] = summary(e) | {"fit": fit, "shift_s": sh}
        e, fit = d.naive_dr_simple(s, shift, whole_bias=res["whole_drive_yaw_bias_dps"])
        simple["clock_removed_whole_drive_bias"] = summary(e) | {"fit": fit, "shift_s": shift}
        res["naive_dr"].append(row)
        res["simple_dr"].append(simple)
    text = json.dumps(res, indent=2)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
