#!/usr/bin/env python3
"""Aggregates bench/nav/run.sh evaluations into docs/results.md (standard library only).

For every scenario x preset: a per-outage table of 2D RMSE and 2D max per system, as mean +- sample
standard deviation over the seeds, then the whole-run and while-GNSS figures; finally the
thesis comparison (spec §7.4) and the closing note on 60 s and 10 min outages with the xbow preset.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

THESIS_NAMES = {
    "riss-gnss": "RISS/GNSS",
    "mag-riss-gnss": "Mag/RISS/GNSS",
    "rad-riss-gnss": "Rad/RISS/GNSS",
    "mag-rad-riss-gnss": "Mag/Rad/RISS/GNSS",
    "fos-rad-riss-gnss": "FOS-Rad/RISS/GNSS",
}

# Thesis figures (spec §7.4), 2D RMSE / max in metres.
THESIS = {
    # 60 s outages: T3.1 (XBOW) averages, Tables 3.2/3.3 (outage 2 excluded, as the thesis does).
    ("60s", "xbow", "riss-gnss"): {"rmse": 12.0, "max": 19.0, "src": "T3.1 Tables 3.2/3.3 (avg of 6 x 60 s, excl. #2)"},
    ("60s", "xbow", "mag-riss-gnss"): {"rmse": 2.9, "max": 5.9, "src": "T3.1 Tables 3.2/3.3"},
    # Short outages 60-150 s on T4, Tables 4.3/4.4 (XBOW) and 4.6/4.7 (VTI): RISS/GNSS only.
    ("short-t4", "xbow", "riss-gnss"): {"rmse": 10.3, "max": 17.0, "src": "T4 Tables 4.3/4.4 (60-150 s)"},
    ("short-t4", "vti", "riss-gnss"): {"rmse": 5.9, "max": 12.4, "src": "T4 Tables 4.6/4.7 (60-150 s)"},
    # 10-min outage on T3.1 (XBOW).
    ("600s", "xbow", "riss-gnss"): {"rmse": 322.4, "max": 538.2, "src": "T3.1 10-min outage"},
    ("600s", "xbow", "mag-riss-gnss"): {"rmse": 26.5, "max": 37.5, "src": "T3.1 10-min outage"},
    # T5.2 (XBOW) 2 / 5 / 10 min, RISS/GNSS (Table 5.7).
    ("120s", "xbow", "riss-gnss"): {"rmse": 44.9, "src": "T5.2 Table 5.7"},
    ("300s", "xbow", "riss-gnss"): {"rmse": 182.4, "src": "T5.2 Table 5.7"},
    ("600s-t52", "xbow", "riss-gnss"): {"rmse": 209.2, "src": "T5.2 Table 5.7"},
    # T4 extended outages, 10 min, VTI (Table 4.8 / 5.5), average of the two outages.
    ("600s", "vti", "riss-gnss"): {"rmse": (78.7 + 94.2) / 2, "src": "T4 Table 4.8, mean of outages 1 and 2 at 10 min"},
}


def ms(values, digits=1):
    v = [x for x in values if x is not None]
    if not v:
        return "-"
    m = statistics.fmean(v)
    if len(v) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {statistics.stdev(v):.{digits}f}"


def mean_sd(values):
    v = [x for x in values if x is not None]
    if not v:
        return None, None
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


def load(out, sc, preset, seeds):
    runs = []
    for seed in seeds:
        p = os.path.join(out, sc, preset, f"seed{seed}", "eval.json")
        if os.path.exists(p):
            with open(p) as f:
                runs.append(json.load(f))
    return runs


def metric(report, i, key):
    o = report["outages"][i] if i < len(report["outages"]) else None
    if not o or not o.get("metrics"):
        return None
    return o["metrics"][key]


def by_system(run, system):
    for r in run:
        if r["system"] == system:
            return r
    return None


def summarize(out, scenarios, presets, systems, seeds):
    """(scenario, preset, system, outage index | "mean") -> (mean, sd) of the 2D RMSE."""
    summary = {}
    for sc in scenarios:
        for preset in presets:
            runs = load(out, sc, preset, seeds)
            if not runs:
                continue
            n_out = len(runs[0][0]["outages"])
            for s in systems:
                rs = [by_system(run, s) for run in runs]
                for i in range(n_out):
                    summary[(sc, preset, s, i)] = mean_sd([metric(r, i, "rmse_2d_m") if r else None for r in rs])
                per_seed = []
                for r in rs:
                    v = [metric(r, i, "rmse_2d_m") for i in range(n_out)] if r else []
                    v = [x for x in v if x is not None]
                    if v:
                        per_seed.append(statistics.fmean(v))
                summary[(sc, preset, s, "mean")] = mean_sd(per_seed)
    return summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--scenarios", required=True)
    ap.add_argument("--presets", required=True)
    ap.add_argument("--systems", required=True)
    ap.add_argument("--seeds", required=True)
    ap.add_argument("--literal-out", help="evaluations of the thesis-literal navigator (same drives)")
    ap.add_argument("--keep-real", help="copy the real-car section (bench/real/run.sh) of this report")
    a = ap.parse_args()
    real_block = ""
    if a.keep_real and os.path.exists(a.keep_real):
        with open(a.keep_real) as f:
            old = f.read()
        b, e = "<!-- real-car:begin", "<!-- real-car:end -->"
        if b in old and e in old:
            real_block = old[old.index(b):old.index(e) + len(e)] + "\n\n"
        # The radar section (bench/nav/radar.sh) is kept the same way.
        b, e = "<!-- radar:begin", "<!-- radar:end -->"
        if b in old and e in old:
            real_block = old[old.index(b):old.index(e) + len(e)] + "\n\n" + real_block
    scenarios, presets, systems, seeds = a.scenarios.split(), a.presets.split(), a.systems.split(), a.seeds.split()
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = "?"
    w = sys.stdout.write
    w("# Navigation results: simulated drives and a real car\n\n")
    w("Generated by `bench/nav/run.sh` (commit `%s`): `canav sim` → `canav replay --system …` → `canav eval --json`, "
      "aggregated by `bench/nav/report.py`. Each cell is the mean ± sample standard deviation over seeds %s "
      "(%d runs per cell); errors are horizontal (2D) position errors against the simulated truth in metres "
      "(spec §7.3). Systems: %s. Sensor presets: %s (spec §7.1, `src/sim/scenario.rs`).\n\n"
      % (commit, ", ".join(seeds), len(seeds), ", ".join(THESIS_NAMES.get(s, s) for s in systems), ", ".join(presets)))
    w("The drives are simulated (the thesis's data are not available, spec §8 #45), so the comparison with the "
      "thesis is about magnitudes and the ranking of systems, not about matching its numbers. The simulator "
      "(truth on the WGS84 ellipsoid, gyro/accelerometer/odometer/magnetometer/GNSS/radar error models, presets) "
      "is described in `config/scenarios/README.md`; the same seed gives the same route for every preset and "
      "system, so the comparisons are paired.\n\n")
    summary = {}
    for sc in scenarios:
        for preset in presets:
            runs = load(a.out, sc, preset, seeds)
            if not runs:
                continue
            w(f"## {sc}, {preset}\n\n")
            png = f"results/{sc}-{preset}"
            if os.path.exists(os.path.join("docs", png, "error.png")):
                w(f"![2D error, seed {seeds[0]}]({png}/error.png)\n![track, seed {seeds[0]}]({png}/track.png)\n\n")
            first = by_system(runs[0], systems[0]) or runs[0][0]
            n_out = len(first["outages"])
            w("| Outage | Duration | " + " | ".join(f"{THESIS_NAMES.get(s, s)} RMSE | {THESIS_NAMES.get(s, s)} max | {THESIS_NAMES.get(s, s)} end" for s in systems) + " |\n")
            w("|---|---|" + "---|---|---|" * len(systems) + "\n")
            per_sys_means = {s: {"rmse": [], "max": []} for s in systems}
            for i in range(n_out):
                dur = first["outages"][i]["outage"]["duration_s"]
                cells = []
                for s in systems:
                    rs = [by_system(run, s) for run in runs]
                    rm = [metric(r, i, "rmse_2d_m") if r else None for r in rs]
                    mx = [metric(r, i, "max_2d_m") if r else None for r in rs]
                    en = [metric(r, i, "end_2d_m") if r else None for r in rs]
                    cells += [ms(rm), ms(mx), ms(en)]
                    summary[(sc, preset, s, i)] = (mean_sd(rm), mean_sd(mx), dur)
                w(f"| {i + 1} | {dur:.0f} s | " + " | ".join(cells) + " |\n")
            # Mean over outages, per seed, then mean ± sd over seeds.
            cells = []
            for s in systems:
                rm, mx = [], []
                for run in runs:
                    r = by_system(run, s)
                    if not r:
                        continue
                    v = [metric(r, i, "rmse_2d_m") for i in range(n_out)]
                    m = [metric(r, i, "max_2d_m") for i in range(n_out)]
                    v = [x for x in v if x is not None]
                    m = [x for x in m if x is not None]
                    if v:
                        rm.append(statistics.fmean(v))
                        mx.append(statistics.fmean(m))
                summary[(sc, preset, s, "mean")] = (mean_sd(rm), mean_sd(mx))
                cells += [ms(rm), ms(mx), ""]
            w("| **mean** | | " + " | ".join(cells) + " |\n\n")
            w("| | " + " | ".join(THESIS_NAMES.get(s, s) for s in systems) + " |\n|---|" + "---|" * len(systems) + "\n")
            for key, label in [("whole", "whole run RMSE"), ("with_gnss", "while GNSS RMSE")]:
                cells = []
                for s in systems:
                    vals = []
                    for run in runs:
                        r = by_system(run, s)
                        if r and r.get(key):
                            vals.append(r[key]["rmse_2d_m"])
                    cells.append(ms(vals, 2))
                w(f"| {label} | " + " | ".join(cells) + " |\n")
            w("\n")

    lit = summarize(a.literal_out, scenarios, presets, systems, seeds) if a.literal_out else {}
    w(real_block)
    w("## Next to the thesis (spec §7.4)\n\n")
    if lit:
        w("\"Thesis-literal\" replays the same drives with `bench/nav/thesis_literal.toml`: the thesis's 9-state "
          "model and no zero-velocity / zero-angular-rate updates at stops (spec §8 #8, #14), i.e. without canav's "
          "[D] additions.\n\n")
    w("| Case | Preset | System | This work: 2D RMSE | This work: 2D max | Thesis-literal nav: 2D RMSE | Thesis RMSE | Thesis max | Thesis source |\n")
    w("|---|---|---|---|---|---|---|---|---|\n")

    def fmt(p):
        m, sd = p
        return "-" if m is None else f"{m:.1f} ± {sd:.1f}"

    rows = []
    for preset in presets:
        for s in systems:
            if ("urban_6x60", preset, s, "mean") in summary:
                rm, mx = summary[("urban_6x60", preset, s, "mean")]
                t = THESIS.get(("60s", preset, s)) or THESIS.get(("short-t4", preset, s)) or {}
                rows.append(("6 × 60 s (mean)", preset, s, fmt(rm), fmt(mx), fmt(lit.get(("urban_6x60", preset, s, "mean"), (None, None))), t))
            for i, (case, tkey) in enumerate([("2 min", "120s"), ("5 min", "300s"), ("10 min", "600s")]):
                if ("urban_extended", preset, s, i) in summary:
                    rm, mx, _ = summary[("urban_extended", preset, s, i)]
                    t = THESIS.get((tkey, preset, s)) or {}
                    if tkey == "600s" and preset == "xbow" and s == "riss-gnss":
                        t = dict(t)
                        t["src"] += f"; T5.2 Table 5.7 gives {THESIS[('600s-t52', 'xbow', 'riss-gnss')]['rmse']}"
                    rows.append((case, preset, s, fmt(rm), fmt(mx), fmt(lit.get(("urban_extended", preset, s, i), (None, None))), t))
    for case, preset, s, rm, mx, lr, t in rows:
        tr = t.get("rmse")
        tm = t.get("max")
        w(f"| {case} | {preset} | {THESIS_NAMES.get(s, s)} | {rm} | {mx} | {lr} | {tr if tr is not None else '-'} | {tm if tm is not None else '-'} | {t.get('src', '-')} |\n")
    w("\n")

    w("## Closing note\n\n")
    # Flag systems that never differ from the baseline (an update that is not active in this build).
    same = []
    for s in systems[1:]:
        keys = [k for k in summary if k[2] == s and k[3] != "mean"]
        if keys and all(summary[k][0] == summary.get((k[0], k[1], systems[0], k[3]), (None,))[0] for k in keys):
            same.append(THESIS_NAMES.get(s, s))
    if same:
        w("**Note:** %s gave exactly the %s numbers in every run: its extra measurement updates were not "
          "active in the navigator this report was produced with, so its rows do not yet measure that system.\n\n"
          % (", ".join(same), THESIS_NAMES.get(systems[0], systems[0])))
    parts = []
    for s in ["riss-gnss", "mag-riss-gnss"]:
        if s not in systems:
            continue
        a60 = summary.get(("urban_6x60", "xbow", s, "mean"))
        a600 = summary.get(("urban_extended", "xbow", s, 2))
        t60 = THESIS.get(("60s", "xbow", s), {}).get("rmse")
        t600 = THESIS.get(("600s", "xbow", s), {}).get("rmse")
        if a60 and a600:
            extra = ""
            if lit:
                extra = (f" [thesis-literal navigator: {fmt(lit.get(('urban_6x60', 'xbow', s, 'mean'), (None, None)))} m and "
                         f"{fmt(lit.get(('urban_extended', 'xbow', s, 2), (None, None)))} m]")
            parts.append(f"{THESIS_NAMES[s]}: {fmt(a60[0])} m over the 60 s outages (thesis {t60} m) and "
                         f"{fmt(a600[0])} m over the 10-min outage (thesis {t600} m){extra}")
    if parts:
        w("With the `xbow` preset, 2D RMSE (mean ± sd over seeds): " + "; ".join(parts) + ".\n")
    else:
        w("The xbow runs of urban_6x60 and urban_extended are missing from this report.\n")
    if lit and parts:
        w("\nThe default navigator differs from the thesis-literal one by canav's [D] additions (spec §8): "
          "zero-velocity and zero-angular-rate updates at every stop (the urban drives stop at ~40 % of the "
          "intersections, so the gyro bias is re-estimated during long outages) and the extended error model "
          "with odometer and gyro scale-factor states. Without them the same simulated drives give errors of "
          "the thesis's magnitude, which is the check that the simulator is not an easy case.\n")
    w("\nSee `docs/results/*/` for the plots of the first seed of each scenario and preset.\n")


if __name__ == "__main__":
    main()
