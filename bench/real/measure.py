#!/usr/bin/env python3
"""Measures a RAV4 drive's sensor and logger characteristics against its truth: the numbers
behind the simulator's `real-car` preset (src/sim/scenario.rs) and the sign table of
src/sim/car_conventions.rs.

Works on the real drive (default) and on a simulated one written with
`canav sim --preset real-car --car toyota_rav4_2017`, so the two can be compared with the same
code (bench/real/compare_sim.py). Standard library only; shares no code with canav.

Usage: bench/real/measure.py [--dir DIR] [--json OUT]
"""
import argparse
import bisect
import json
import math
import os
import statistics as st
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import rav4_data as r  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../..")


def fit(xs, ys):
    """Least-squares slope, intercept and correlation of ys on xs."""
    mx, my = st.fmean(xs), st.fmean(ys)
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    return sxy / sxx, my - sxy / sxx * mx, sxy / math.sqrt(sxx * syy)


def lstsq(X, Y):
    n = len(X[0])
    A = [[sum(x[i] * x[j] for x in X) for j in range(n)] for i in range(n)]
    b = [sum(x[i] * y for x, y in zip(X, Y)) for i in range(n)]
    M = [A[i] + [b[i]] for i in range(n)]
    for i in range(n):
        p = max(range(i, n), key=lambda k: abs(M[k][i]))
        M[i], M[p] = M[p], M[i]
        for k in range(n):
            if k != i:
                f = M[k][i] / M[i][i]
                M[k] = [a - f * c for a, c in zip(M[k], M[i])]
    return [M[i][n] / M[i][i] for i in range(n)]


def block_mean(series, ts, a, b):
    i, j = bisect.bisect_left(ts, a), bisect.bisect_left(ts, b)
    return st.fmean(v for _, v in series[i:j]) if j > i else None


def stamp_jitter(ts):
    """Standard deviation and 5/95 % of the stamps around the best regular grid, s."""
    n = len(ts)
    mi, mt = (n - 1) / 2, st.fmean(ts)
    per = sum((i - mi) * (t - mt) for i, t in enumerate(ts)) / sum((i - mi) ** 2 for i in range(n))
    res = sorted(t - (mt + per * (i - mi)) for i, t in enumerate(ts))
    return {"period_s": per, "sd_s": st.pstdev(res), "p5_s": res[n // 20], "p95_s": res[-n // 20]}


def gm_fit(ser, dt):
    """Standard deviation (mean removed), 1/e correlation time and lag-1 correlation."""
    m = st.fmean(ser)
    z = [v - m for v in ser]
    var = st.fmean(v * v for v in z)
    ac = [sum(a * b for a, b in zip(z, z[k:])) / (len(z) - k) / var for k in range(min(len(z) // 2, 300))]
    tau = next((k * dt for k, c in enumerate(ac) if c < math.exp(-1)), None)
    return {"sd_m": math.sqrt(var), "tau_s": tau, "lag1_corr": ac[1]}


def measure(d, can, nmea, truth_file):
    pt = r.load_dbc(os.path.join(ROOT, "dbc/opendbc/toyota_rav4_2017_pt_generated.dbc"))
    adas = r.load_dbc(os.path.join(ROOT, "dbc/opendbc/toyota_adas.dbc"))
    frames = r.read_candump(os.path.join(d, can))
    tr = r.read_truth(os.path.join(d, truth_file))
    fixes = r.read_nmea(os.path.join(d, nmea))
    loc = r.Local(tr[0][1], tr[0][2])
    tt = [x[0] for x in tr]
    en = [loc.en(x[1], x[2]) for x in tr]
    sp = [x[4] for x in tr]
    hh = [x[3] for x in tr]
    az = []
    for i in range(len(tr)):
        a, b = max(0, i - 1), min(len(tr) - 1, i + 1)
        az.append(math.atan2(en[b][0] - en[a][0], en[b][1] - en[a][1]))
    out = {"dir": os.path.abspath(d)}

    kin = r.signals(frames, pt, "can0", 36, ["YAW_RATE", "ACCEL_Y"])
    yr, ay = kin["YAW_RATE"], kin["ACCEL_Y"]
    ax = r.signals(frames, pt, "can0", 552, ["ACCEL_X"])["ACCEL_X"]
    yts, ayts, axts = [t for t, _ in yr], [t for t, _ in ay], [t for t, _ in ax]
    # 1 s blocks: truth course rate (CCW positive, deg/s), centripetal v·ω, dv/dt, g·grade.
    rows = []
    t = tt[0] + 0.5
    while t + 1 < tt[-1]:
        i0, i1 = bisect.bisect_left(tt, t), bisect.bisect_left(tt, t + 1)
        if min(sp[i0:i1 + 1]) < 3.0:
            t += 1
            continue
        dts = tt[i1] - tt[i0]
        w = -math.degrees((az[i1] - az[i0] + math.pi) % (2 * math.pi) - math.pi) / dts
        vm = st.fmean(sp[i0:i1 + 1])
        rows.append({
            "w": w,
            "vw": vm * math.radians(w),
            "dv": (sp[i1] - sp[i0]) / dts,
            "ggrade": 9.80665 * ((hh[i1] - hh[i0]) / dts) / vm if vm > 1 else 0.0,
            "yaw": block_mean(yr, yts, t, t + 1),
            "ay": block_mean(ay, ayts, t, t + 1),
            "ax": block_mean(ax, axts, t, t + 1),
        })
        t += 1
    rows = [x for x in rows if None not in (x["yaw"], x["ay"], x["ax"])]
    s, c, corr = fit([x["w"] for x in rows], [x["yaw"] for x in rows])
    vals = sorted(set(round(v, 4) for _, v in yr))
    steps = sorted(set(round(b - a, 4) for a, b in zip(vals, vals[1:])))
    # Zero offset: yaw − truth course rate per 10 s block.
    blocks = []
    for b0 in range(0, int(round(tt[-1] - tt[0])) - 9, 10):
        i0, i1 = bisect.bisect_left(tt, tt[0] + b0), bisect.bisect_left(tt, tt[0] + b0 + 10) - 1
        if min(sp[i0:i1 + 1]) < 3.0:
            continue  # the course of a (nearly) standing car is not defined
        da = (az[i1] - az[i0] + math.pi) % (2 * math.pi) - math.pi
        blocks.append(block_mean(yr, yts, tt[i0], tt[i1]) + math.degrees(da) / (tt[i1] - tt[i0]))
    win = []
    t = tt[0]
    while t + 0.5 < tt[-1]:
        v = [x for tq, x in yr[bisect.bisect_left(yts, t):bisect.bisect_left(yts, t + 0.5)]]
        if len(v) > 5:
            win.append(st.pstdev(v))
        t += 0.5
    out["yaw_rate"] = {
        "vs_truth_ccw_rate_1s": {"slope": s, "intercept_dps": c, "corr": corr},
        "sign": "left/CCW positive" if s > 0 else "right/CW positive",
        "grid_steps_dps": steps[:3],
        "grid_point_nearest_zero_dps": min(vals, key=abs),
        "zero_offset_dps": st.fmean(blocks),
        "zero_offset_10s_blocks_dps": blocks,
        "zero_offset_block_sd_dps": st.pstdev(blocks),
        "sample_sd_in_0.5s_dps": st.median(win),
    }
    s, c, corr = fit([x["vw"] for x in rows], [x["ay"] for x in rows])
    out["accel_y"] = {
        "vs_ccw_centripetal_1s": {"slope": s, "intercept_mps2": c, "corr": corr},
        "sign": "left positive (ISO)" if s > 0 else "right positive (canav)",
    }
    cx = lstsq([(1.0, x["dv"], x["ggrade"]) for x in rows], [x["ax"] for x in rows])
    out["accel_x"] = {
        "fit": {"bias_mps2": cx[0], "dv_dt_coef": cx[1], "g_grade_coef": cx[2]},
        "gravity": "included" if cx[2] > 0.5 else "removed",
        "grade_sd_pct": st.pstdev(x["ggrade"] for x in rows) / 9.80665 * 100,
    }
    names = ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"]
    ws = r.signals(frames, pt, "can0", 170, names)
    scales = {}
    for n in names:
        num = den = 0.0
        for t, v in ws[n]:
            s_ = r.interp(tt, sp, t)
            if s_ is not None:
                num += v / 3.6 * s_
                den += s_ * s_
        scales[n[-2:]] = num / den
    out["wheels"] = {"scale_vs_truth": scales, "mean": st.fmean(scales.values()), "sd": st.pstdev(scales.values())}
    out["can_stamps"] = {
        name: stamp_jitter([t for t, b, i, _ in frames if b == "can0" and i == mid])
        for name, mid in (("KINEMATICS", 36), ("WHEEL_SPEEDS", 170), ("ACCELEROMETER", 552))
    }
    gear = r.signals(frames, pt, "can0", 956, ["GEAR"])["GEAR"]
    out["gear_values"] = sorted(set(v for _, v in gear))
    # Radar REL_SPEED sign: stationary objects read −v if positive = opening.
    neg = pos = 0
    for t, b, i, dd in frames:
        if b == "can1" and 528 <= i < 544:
            sg = adas[i]
            if sg["VALID"].decode(dd) == 1 and sg["LONG_DIST"].decode(dd) < 250:
                v = r.interp(tt, sp, t)
                rs = sg["REL_SPEED"].decode(dd)
                if v is not None and v > 5:
                    neg += abs(rs + v) < 1.0
                    pos += abs(rs - v) < 1.0
    out["radar_rel_speed"] = {"tracks_at_minus_v": neg, "tracks_at_plus_v": pos}

    # GNSS: clock shift, errors after it.
    lo, hi = tt[0] + 5, tt[-1] - 5

    def errs(shift):
        e = []
        for t, lat, lon, h, *_ in fixes:
            tl = t + shift
            if lo <= tl < hi:
                p = r.interp(tt, en, tl)
                if p is not None:
                    q = loc.en(lat, lon)
                    e.append((tl, q[0] - p[0], q[1] - p[1], h - r.interp(tt, hh, tl)))
        return e

    def rm(e):
        return math.sqrt(st.fmean(x * x + y * y for _, x, y, _ in e))

    best = min((rm(errs(k / 1000)), k / 1000) for k in range(-300, 301))
    e = errs(best[1])
    al, cr = [], []
    for tl, de, dn, _ in e:
        i = bisect.bisect_left(tt, tl)
        a, b = en[min(i + 1, len(en) - 1)], en[max(i - 1, 0)]
        hx, hy = a[0] - b[0], a[1] - b[1]
        L = math.hypot(hx, hy) or 1.0
        al.append((de * hx + dn * hy) / L)
        cr.append((-de * hy + dn * hx) / L)
    dt = st.median(b[0] - a[0] for a, b in zip(e, e[1:]))
    spd = [s_ - r.interp(tt, sp, t + best[1]) for t, _, _, _, s_, _ in fixes
           if s_ is not None and lo <= t + best[1] < hi]
    out["gnss"] = {
        "rmse_as_stamped_m": rm(errs(0.0)),
        "best_shift_s": best[1],
        "rmse_best_shift_m": best[0],
        "logger_minus_gnss_s": best[1],
        "mean_along_m": st.fmean(al),
        "mean_left_m": st.fmean(cr),
        "mean_up_m": st.fmean(x[3] for x in e),
        "up_sd_m": st.pstdev(x[3] for x in e),
        "east": gm_fit([x[1] for x in e], dt),
        "north": gm_fit([x[2] for x in e], dt),
        "speed_err_sd_mps": st.pstdev(spd),
        "rate_hz": 1.0 / dt,
    }
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", help="drive folder (default: the real RAV4 fixture)")
    ap.add_argument("--json", help="write the measurements here")
    a = ap.parse_args()
    if a.dir:
        d, files = a.dir, ("can.candump.log", "gnss.nmea", "truth.csv")
    else:
        d = r.shared_dir()
        if d is None:
            raise SystemExit("SKIPPED: shared/fixtures/real/rav4_comma2k19 not found (set CANAV_SHARED)")
        files = ("rav4.candump.log", "rav4.nmea", "truth.csv")
    m = measure(d, *files)
    text = json.dumps(m, indent=2)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
