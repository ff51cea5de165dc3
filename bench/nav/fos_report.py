#!/usr/bin/env python3
"""FOS pipeline against every single-EKF system on the same drives (issue 10's criterion).

Reads the eval.json files bench/nav/run.sh wrote under OUT/<scenario>/<preset>/seed<N>/ and
prints, per scenario and preset, the outage RMSE of each system (mean ± sd over seeds), the
best single-EKF system by mean RMSE over the outages, and FOS against it: the mean improvement
and the worst per-outage ratio (the criterion: ≥ 20 % better in mean, never > 5 % worse).

usage: bench/nav/fos_report.py --out DIR [--out DIR ...] --scenario S --preset P --seeds "1 2 3"
"""
import argparse
import json
import os
import statistics as st

FOS = "fos-rad-riss-gnss"
NAMES = {
    "riss-gnss": "RISS/GNSS",
    "mag-riss-gnss": "Mag/RISS/GNSS",
    "rad-riss-gnss": "Rad/RISS/GNSS",
    "mag-rad-riss-gnss": "Mag/Rad/RISS/GNSS",
    FOS: "FOS",
}


def load(outs, sc, preset, seeds):
    """{system: [[rmse per outage] per seed]} and the outage durations."""
    res, durs = {}, None
    for seed in seeds:
        for out in outs:
            f = os.path.join(out, sc, preset, f"seed{seed}", "eval.json")
            if not os.path.exists(f):
                continue
            for s in json.load(open(f)):
                r = [o["metrics"]["rmse_2d_m"] for o in s["outages"]]
                durs = [o["outage"]["duration_s"] for o in s["outages"]]
                res.setdefault(s["system"], {})[seed] = r
    return {k: [v[s] for s in seeds if s in v] for k, v in res.items()}, durs


def ms(v):
    return f"{st.mean(v):.2f} ± {st.stdev(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", action="append", required=True)
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--preset", required=True)
    ap.add_argument("--seeds", default="1 2 3")
    a = ap.parse_args()
    seeds = a.seeds.split()
    res, durs = load(a.out, a.scenario, a.preset, seeds)
    systems = [s for s in NAMES if s in res]
    n_out = len(durs)
    # Per system: per-outage mean over seeds, and the mean over outages (of the seed means).
    per = {s: [st.mean(run[i] for run in res[s]) for i in range(n_out)] for s in systems}
    mean = {s: st.mean(per[s]) for s in systems}
    print(f"### {a.scenario}, {a.preset} (seeds {', '.join(seeds)}; 2D RMSE per outage, m, mean ± sd over seeds)\n")
    print("| Outage | Duration | " + " | ".join(NAMES[s] for s in systems) + " |")
    print("|---|---|" + "---|" * len(systems))
    for i in range(n_out):
        cells = [ms([run[i] for run in res[s]]) for s in systems]
        print(f"| {i + 1} | {durs[i]:.0f} s | " + " | ".join(cells) + " |")
    print("| **mean** | | " + " | ".join(f"**{mean[s]:.2f}**" for s in systems) + " |")
    singles = [s for s in systems if s != FOS]
    if FOS in per and singles:
        best = min(singles, key=lambda s: mean[s])
        imp = (mean[best] - mean[FOS]) / mean[best] * 100
        worst = max(per[FOS][i] / per[best][i] - 1 for i in range(n_out)) * 100
        print()
        print(
            f"Best single EKF: {NAMES[best]} ({mean[best]:.2f} m). FOS {mean[FOS]:.2f} m: "
            f"{imp:+.1f} % in mean RMSE (target ≥ +20 %); worst outage {worst:+.1f} % against it "
            f"(target ≤ +5 %)."
        )
    print()


if __name__ == "__main__":
    main()
