"""Which yaw-rate sources the real RAV4 drive has, against comma's reference (issue 9 diagnosis;
no canav code).

The radar-aided outages of the drive are limited by the heading between landmark windows, i.e.
by the yaw-rate sensor (KINEMATICS YAW_RATE, 0.244 deg/s steps). A second, independent yaw rate
would be information the filter does not use yet: the wheel-speed differential
(v_right - v_left) / track of the rear and of the front axle (WHEEL_SPEEDS, 0.01 km/h steps,
track 1.61 m). This prints, for each source (positive left, as the gyro):

1. the mean error against the reference yaw rate in 5 s blocks (the reference heading is the
   direction of its track, positions 0.25 s either side; its rate the heading's change over
   0.5 s), i.e. how steady each source's bias is;
2. for 30 s windows starting at t0+10..30 s, the heading error and the cross-track error
   (the heading error integrated at the reference speed) at the window's end, integrating the
   source with its bias taken as its mean error over the 25 s before the window: a best case
   for a filter that learns the bias from GNSS (here it is learned from the reference itself).

Usage: python3 bench/real/yaw_sources.py   (standard library only; finds the fixture like
bench/real/measure.py)
"""
import math
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import rav4_data as R  # noqa: E402

TRACK_M = 1.61  # config/vehicles/toyota_rav4_2017.toml [vehicle] track_width_m
KPH = 1 / 3.6


def main():
    d = R.shared_dir()
    if d is None:
        print("SKIPPED: real RAV4 fixture not found (set CANAV_SHARED)", file=sys.stderr)
        return 2
    here = os.path.dirname(os.path.abspath(__file__))
    dbc = R.load_dbc(os.path.join(here, "../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc"))
    frames = R.read_candump(os.path.join(d, "rav4.candump.log"))
    ws = R.signals(frames, dbc, "can0", 170,
                   ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"])
    gyro = R.signals(frames, dbc, "can0", 36, ["YAW_RATE"])["YAW_RATE"]
    truth = R.read_truth(os.path.join(d, "truth.csv"))
    loc = R.Local(truth[0][1], truth[0][2])
    ts = [r[0] for r in truth]
    en = [loc.en(r[1], r[2]) for r in truth]
    speed = [r[4] for r in truth]

    def ref_rate(t):  # rad/s, positive left (counter-clockwise)
        a, b = R.track_heading(ts, en, t - 0.25), R.track_heading(ts, en, t + 0.25)
        if a is None or b is None:
            return None
        dh = (b - a + math.pi) % (2 * math.pi) - math.pi
        return -dh / 0.5

    t0 = R.T0
    sources = {
        "gyro": [(t - t0, math.radians(v)) for t, v in gyro],
        "rear differential": [(a[0] - t0, (b[1] - a[1]) * KPH / TRACK_M)
                              for a, b in zip(ws["WHEEL_SPEED_RL"], ws["WHEEL_SPEED_RR"])],
        "front differential": [(a[0] - t0, (b[1] - a[1]) * KPH / TRACK_M)
                               for a, b in zip(ws["WHEEL_SPEED_FL"], ws["WHEEL_SPEED_FR"])],
    }
    # Error series (t, source - reference), where the reference is defined.
    err = {}
    for name, s in sources.items():
        e = []
        for t, v in s:
            r = ref_rate(t + t0)
            if r is not None:
                e.append((t, v - r))
        err[name] = e

    names = list(sources)
    blocks = range(0, 60, 5)
    # Mean error of each source in each 5 s block (None where it has no sample).
    means = {n: [statistics.mean(x) if (x := [v for t, v in err[n] if b0 <= t < b0 + 5]) else None
                 for b0 in blocks] for n in names}
    print("mean error against the reference yaw rate in 5 s blocks, deg/s")
    print("| block, s | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for k, b0 in enumerate(blocks):
        cells = [f"{math.degrees(means[n][k]):+.3f}" if means[n][k] is not None else "" for n in names]
        print(f"| {b0}-{b0 + 5} | " + " | ".join(cells) + " |")
    print("| sd of the block means | " + " | ".join(
        f"{math.degrees(statistics.stdev([m for m in means[n] if m is not None])):.3f}" for n in names) + " |")

    print()
    print("30 s windows, bias = mean error over the 25 s before (from the reference): heading "
          "error, deg / cross-track error, m, at the window's end")
    print("| window | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for start in (10, 15, 20, 25, 30):
        cells = []
        for n in names:
            cal = [v for t, v in err[n] if max(0.5, start - 25) <= t < start]
            bias = statistics.mean(cal)
            dpsi = cross = 0.0
            last = start
            for t, v in err[n]:
                if not start <= t < start + 30:
                    continue
                dt = t - last
                last = t
                dpsi += (v - bias) * dt
                cross += R.interp(ts, speed, t + t0) * dpsi * dt
            cells.append(f"{math.degrees(dpsi):+.2f} / {cross:+.2f}")
        print(f"| t0+{start} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
