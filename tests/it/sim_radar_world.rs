//! The simulator's radar world looks like the real RAV4 drive's ACC radar (`shared/fixtures/
//! real/rav4_comma2k19`, bus `can1`): both go through the same path (TRACK_A/B frames, the RAV4
//! profile, `VehicleDecoder`), and the statistics of the decoded object lists are compared. The
//! expectations are the real drive's, measured here from its log and comma's reference speed.

use canav::bus::candump::CandumpReader;
use canav::bus::CanFrame;
use canav::nav::{Event, Measurement, RadarTarget};
use canav::sim::can_car::{load_dbcs, write_candump_car};
use canav::sim::car_conventions::TOYOTA_RAV4_2017;
use canav::sim::scenario::Scenario;
use canav::sim::simulate;
use canav::vehicle::{VehicleDecoder, VehicleProfile};

use crate::common::{root, shared_or_skip};

/// Object-list statistics of a drive, over radar cycles with the host above 5 m/s.
#[derive(Debug)]
struct Stats {
    cycles: usize,
    median_valid: f64,
    stationary_frac: f64,
    stationary_lat_median_m: f64,
    stationary_range_q05_m: f64,
    range_median_m: f64,
    /// Share of the moving returns in the own lane (|lateral| < 1.2 m).
    own_lane_frac: f64,
    /// Median range of the in-lane moving returns (mostly the lead), m.
    in_lane_range_median_m: f64,
    /// RMS lateral step of stationary objects between consecutive scans, m.
    stationary_lat_step_rms_m: f64,
}

fn quantile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn decode(frames: &[CanFrame]) -> Vec<Event> {
    let profile =
        VehicleProfile::from_file(&root().join("config/vehicles/toyota_rav4_2017.toml")).unwrap();
    let mut dec = VehicleDecoder::new(&profile).unwrap();
    let mut ev = Vec::new();
    for f in frames {
        dec.decode(f, &mut ev);
    }
    dec.finish(&mut ev);
    ev
}

/// `speed(t)`: the reference speed at CAN time t.
fn stats(events: &[Event], speed: impl Fn(f64) -> f64) -> Stats {
    let (mut counts, mut all_range) = (Vec::new(), Vec::new());
    let (mut stat_lat, mut stat_range, mut lane_range) = (Vec::new(), Vec::new(), Vec::new());
    let (mut n_stat, mut n_moving, mut n_own) = (0usize, 0usize, 0usize);
    // One event per scan: the decoder groups the RAV4's out-of-order slots by the scan's
    // COUNTER (profile `cycle_counter`).
    let scans: Vec<(f64, &Vec<RadarTarget>)> = events
        .iter()
        .filter_map(|e| match &e.m {
            Measurement::Radar(ts) => Some((e.t, ts)),
            _ => None,
        })
        .collect();
    // Lateral step of one stationary object between consecutive scans (same slot, 20-90 m):
    // the radar's lateral noise as the landmark heading aid sees it.
    let mut lat_steps: Vec<f64> = Vec::new();
    let mut prev_stat: Vec<(u16, f64)> = Vec::new();
    for (t, ts) in &scans {
        let v = speed(*t);
        if v < 5.0 {
            prev_stat.clear();
            continue;
        }
        let mut stat_now = Vec::new();
        counts.push(ts.len() as f64);
        for t in ts.iter() {
            all_range.push(t.range_m);
            // Stationary: closing at the host speed (within 1 m/s: cos of the bearing, noise).
            let stationary = t.rel_speed_mps.is_some_and(|r| (r + v).abs() < 1.0);
            if stationary {
                if (20.0..=90.0).contains(&t.range_m) {
                    stat_now.push((t.id, t.lateral_m));
                    if let Some((_, l)) = prev_stat.iter().find(|(id, _)| *id == t.id) {
                        let d = t.lateral_m - l;
                        if d.abs() < 1.0 {
                            lat_steps.push(d);
                        }
                    }
                }
                n_stat += 1;
                stat_lat.push(t.lateral_m.abs());
                stat_range.push(t.range_m);
            } else {
                n_moving += 1;
                if t.lateral_m.abs() < 1.2 {
                    n_own += 1;
                    lane_range.push(t.range_m);
                }
            }
        }
        prev_stat = stat_now;
    }
    let n = (n_stat + n_moving).max(1) as f64;
    Stats {
        cycles: counts.len(),
        median_valid: quantile(counts, 0.5),
        stationary_frac: n_stat as f64 / n,
        stationary_lat_median_m: quantile(stat_lat, 0.5),
        stationary_range_q05_m: quantile(stat_range, 0.05),
        range_median_m: quantile(all_range, 0.5),
        own_lane_frac: n_own as f64 / n_moving.max(1) as f64,
        in_lane_range_median_m: quantile(lane_range, 0.5),
        stationary_lat_step_rms_m: (lat_steps.iter().map(|d| d * d).sum::<f64>()
            / lat_steps.len().max(1) as f64)
            .sqrt(),
    }
}

fn read_frames(bytes: &[u8]) -> Vec<CanFrame> {
    let mut rd = CandumpReader::new(bytes);
    let mut out = Vec::new();
    while let Some(f) = rd.next_frame() {
        out.push(f);
    }
    out
}

fn real_stats() -> Option<Stats> {
    let log = shared_or_skip("fixtures/real/rav4_comma2k19/rav4.candump.log")?;
    let truth = shared_or_skip("fixtures/real/rav4_comma2k19/truth.csv")?;
    let rows: Vec<(f64, f64)> = std::fs::read_to_string(truth)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (f.len() == 5).then(|| (f[0], f[4]))
        })
        .collect();
    let speed = |t: f64| {
        let i = rows.partition_point(|r| r.0 < t).min(rows.len() - 1);
        rows[i].1
    };
    let ev = decode(&read_frames(&std::fs::read(log).unwrap()));
    Some(stats(&ev, speed))
}

fn sim_stats(seed: u64) -> Stats {
    let sc = Scenario::from_file(&root().join("config/scenarios/real_car_highway.toml")).unwrap();
    let s = simulate(&sc, None, Some(seed)).unwrap();
    let dbcs = load_dbcs(&TOYOTA_RAV4_2017, &root()).unwrap();
    let mut buf = Vec::new();
    write_candump_car(
        &s.records,
        s.logger_unix(0.0),
        &TOYOTA_RAV4_2017,
        &dbcs,
        s.stamping(),
        &mut buf,
    )
    .unwrap();
    let ev = decode(&read_frames(&buf));
    let t0 = s.logger_unix(0.0);
    stats(&ev, |t| {
        let k = (((t - t0) * 200.0).round().max(0.0) as usize).min(s.truth.len() - 1);
        s.truth[k].speed_mps
    })
}

#[test]
fn simulated_radar_world_matches_the_real_rav4_object_list_requires_shared() {
    let Some(real) = real_stats() else {
        return;
    };
    eprintln!("real: {real:?}");
    // The real drive as measured here: 1200 cycles at 20 Hz, 8 valid tracks per cycle (median),
    // 14 % of the returns stationary, posts at 6.1 m either side seen from ~22 m outward, all
    // ranges' median 58 m, the own lane's moving returns (mostly the lead) at 38 m median and
    // 35 % of the moving returns. Simulated seeds 1-3 measured: 7-9 (mean 8.0), 14-17 % (16 %),
    // 5.9-6.2 m, 20.6-21.3 m, 50-61 m (55 m), 46-51 m (48 m), 26-45 % (34 %).
    assert_eq!(real.cycles, 1200);
    assert_eq!(real.median_valid, 8.0);
    assert!((real.stationary_frac - 0.141).abs() < 0.01, "{real:?}");
    // Seeds differ (7 of 10 vehicles' lanes are random), so the seeds' mean is compared.
    let runs: Vec<Stats> = (1..=3).map(sim_stats).collect();
    for r in &runs {
        eprintln!("sim: {r:?}");
        assert!(r.cycles > 1000, "{r:?}");
    }
    let mean = |f: fn(&Stats) -> f64| runs.iter().map(f).sum::<f64>() / runs.len() as f64;
    let d = |f: fn(&Stats) -> f64| (mean(f) - f(&real)).abs();
    assert!(d(|s| s.median_valid) <= 1.0, "valid per cycle");
    assert!(d(|s| s.stationary_frac) < 0.03, "stationary share");
    assert!(d(|s| s.stationary_lat_median_m) < 0.3, "post offset");
    assert!(d(|s| s.stationary_range_q05_m) < 2.0, "nearest posts");
    assert!(d(|s| s.range_median_m) < 8.0, "range median");
    // The weakest match (the real own lane often holds a second car seen past the lead).
    assert!(d(|s| s.own_lane_frac) < 0.15, "own-lane share");
    assert!(d(|s| s.in_lane_range_median_m) < 12.0, "lead range");
    // Lateral step of a stationary object from scan to scan (what the landmark heading aid
    // differences): real 0.034 m; simulated 0.058-0.072 m (mean 0.064 m). The simulated radar
    // is noisier scan to scan than the RAV4's (its tracker smooths harder), so simulated
    // landmark results are not optimistic; it must stay that way and not run away.
    let step = mean(|s| s.stationary_lat_step_rms_m);
    assert!(
        (real.stationary_lat_step_rms_m - 0.034).abs() < 0.005,
        "{real:?}"
    );
    assert!(
        step > real.stationary_lat_step_rms_m && step < 2.5 * real.stationary_lat_step_rms_m,
        "sim {step} vs real {}",
        real.stationary_lat_step_rms_m
    );
}
