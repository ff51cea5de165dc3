//! The `real-car` sensor preset behaves like the real car it was measured on: expectations are
//! analytic (g·grade, the clock offset times the speed, a Gauss-Markov process's correlation)
//! or re-measured on the real RAV4 drive in `shared/` — never taken from the simulator's code.

use std::collections::HashMap;

use canav::bus::candump::CandumpReader;
use canav::bus::CanFrame;
use canav::dbc::Dbc;
use canav::gnss::log::read_nmea_file;
use canav::sim::can_car::{toyota_checksum, write_candump_car};
use canav::sim::car_conventions::TOYOTA_RAV4_2017;
use canav::sim::eval::read_truth_csv;
use canav::sim::scenario::{Scenario, Sensors, REAL_CAR};
use canav::sim::sensors::RecordKind;
use canav::sim::{geo, output, simulate, SimOutput};

use crate::common::{root, shared_or_skip};

const G: f64 = 9.80665;

fn sim(text: &str, preset: Option<&str>, seed: u64) -> SimOutput {
    simulate(&Scenario::parse(text).unwrap(), preset, Some(seed)).unwrap()
}

/// A straight road at 72 km/h, heading north.
fn straight(length_m: f64, extra: &str) -> String {
    format!(
        "[sensors]\npreset = \"real-car\"\n{extra}\n[route]\ninitial_stop_s = 2.0\nfinal_stop_s = 1.0\n\
         [[route.segment]]\nkind = \"straight\"\nlength_m = {length_m}\nspeed_kph = 72.0\n"
    )
}

fn rav4_frames(s: &SimOutput) -> Vec<CanFrame> {
    let dbcs = canav::sim::can_car::load_dbcs(&TOYOTA_RAV4_2017, &root()).unwrap();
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
    let mut rd = CandumpReader::new(&buf[..]);
    let mut out = Vec::new();
    while let Some(f) = rd.next_frame() {
        out.push(f);
    }
    out
}

fn yaw_records(s: &SimOutput, t_from: f64, t_to: f64) -> Vec<f64> {
    s.records
        .iter()
        .filter(|r| r.t >= t_from && r.t < t_to)
        .filter_map(|r| match r.kind {
            RecordKind::YawAccel { yaw_dps, .. } => Some(yaw_dps),
            _ => None,
        })
        .collect()
}

#[test]
fn yaw_rate_sits_on_the_toyota_grid_around_its_zero_offset() {
    // Toyota's YAW_RATE: factor 0.244 °/s with offset −125, so the grid points are
    // −125 + k·0.244 and the one nearest zero is −0.072 °/s.
    let mut means = Vec::new();
    for seed in 1..=4 {
        let s = sim(&straight(1500.0, ""), None, seed);
        let v = yaw_records(&s, 5.0, 70.0);
        assert!(v.len() > 5000);
        for y in &v {
            let k = (y + 125.0) / 0.244;
            assert!((k - k.round()).abs() < 1e-6, "{y} is off the grid");
        }
        // Noise dithers the quantizer between neighbouring steps, as on the real car.
        let mut distinct: Vec<i64> = v.iter().map(|y| (y * 1000.0).round() as i64).collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert!(distinct.len() >= 3, "{distinct:?}");
        means.push(v.iter().sum::<f64>() / v.len() as f64);
    }
    // Straight road: the true rate is Earth rate only (0.0025 °/s here). The real RAV4 read
    // −0.403 °/s on average; per run the offset varies by ~0.03 °/s (turn-on + wander).
    let m = means.iter().sum::<f64>() / means.len() as f64;
    assert!((m + 0.40).abs() < 0.05, "mean yaw {m} °/s, runs {means:?}");
}

#[test]
fn longitudinal_accelerometer_is_gravity_free_on_a_hill() {
    // Same road with a long 8 % hill at constant speed: a specific-force accelerometer reads
    // g·sin(atan 0.08) = 0.782 m/s² more on the hill than on the flat; a gravity-free one
    // (Toyota's ACCEL_X, the `real-car` preset) reads the same (dv/dt = 0).
    let text = |preset: &str| {
        format!(
            "[sensors]\npreset = \"{preset}\"\n[route]\ninitial_stop_s = 2.0\nfinal_stop_s = 1.0\n\
             [[route.segment]]\nkind = \"straight\"\nlength_m = 600.0\nspeed_kph = 50.0\n\
             [[route.segment]]\nkind = \"hill\"\nlength_m = 1200.0\ngrade_pct = 8.0\nspeed_kph = 50.0\nramp_m = 50.0\n"
        )
    };
    let lon_mean = |s: &SimOutput, from_m: f64, to_m: f64| {
        let idx: Vec<f64> = s
            .truth
            .iter()
            .filter(|t| t.dist_m >= from_m && t.dist_m < to_m)
            .map(|t| t.t)
            .collect();
        let (a, b) = (idx[0], idx[idx.len() - 1]);
        let v: Vec<f64> = s
            .records
            .iter()
            .filter(|r| r.t >= a && r.t < b)
            .filter_map(|r| match r.kind {
                RecordKind::YawAccel { lon_mps2, .. } => Some(lon_mps2),
                _ => None,
            })
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let g_grade = G * (0.08f64.atan()).sin();
    for (preset, expect) in [(REAL_CAR, 0.0), ("xbow", g_grade)] {
        let s = sim(&text(preset), None, 5);
        // Flat: 150..550 m; hill plateau: 1000..1600 m (after the 50 m ramp).
        let d = lon_mean(&s, 1000.0, 1600.0) - lon_mean(&s, 150.0, 550.0);
        assert!(
            (d - expect).abs() < 0.05 + 0.03 * expect,
            "{preset}: hill − flat = {d:.3} m/s², expected {expect:.3}"
        );
    }
}

#[test]
fn logger_clock_runs_85_ms_behind_the_gnss_time_tags() {
    // Error-free receiver, so only the clocks differ: the fixes written with GNSS time tags
    // match the truth (logger clock) best when shifted by −85 ms, and as stamped they are off
    // by 0.085 s × the speed along the track.
    let text = straight(
        1500.0,
        "[sensors.gnss]\nsigma_h_m = 0.0\nwhite_h_m = 0.0\nlever_arm_m = [0.0, 0.0, 0.0]\n",
    );
    let s = sim(&text, None, 2);
    let dir = tempfile::tempdir().unwrap();
    output::write_text_outputs(&s, dir.path()).unwrap();
    let (fixes, _) = read_nmea_file(&dir.path().join("gnss.nmea"), None).unwrap();
    let truth = read_truth_csv(&dir.path().join("truth.csv")).unwrap();
    let t_lo = truth[0].t_unix + 10.0;
    let t_hi = truth[truth.len() - 1].t_unix - 10.0;
    let rmse = |shift: f64| {
        let (mut s2, mut n) = (0.0, 0);
        for f in &fixes {
            let t = f.t_unix + shift;
            if t < t_lo || t > t_hi {
                continue;
            }
            let r = canav::sim::truth::interpolate(&truth, t).unwrap();
            let (de, dn) = geo::en_offset_m(r.lat_deg, r.lon_deg, r.height_m, f.lat_deg, f.lon_deg);
            s2 += de * de + dn * dn;
            n += 1;
        }
        (s2 / f64::from(n)).sqrt()
    };
    let best = (-200..=200)
        .map(|ms| (rmse(f64::from(ms) * 1e-3), ms))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    assert!((best.1 + 85i32).abs() <= 2, "best shift {} ms", best.1);
    assert!(best.0 < 0.05, "residual {} m", best.0);
    let as_stamped = rmse(0.0);
    assert!(
        (as_stamped - 0.085 * 20.0).abs() < 0.1,
        "as stamped {as_stamped} m, expected 0.085 s × 20 m/s"
    );
}

#[test]
fn gnss_error_is_time_correlated_and_offset_by_the_antenna() {
    // 25 minutes due north. The preset's receiver: a 0.10 m Gauss-Markov error with τ = 7 s
    // plus 0.06 m white noise per axis, and an antenna 0.38 m left of the reference point and
    // 1.06 m up. Analytic expectations for the demeaned error: correlation at lag Δ =
    // e^(−Δ/τ)·σ²/(σ² + w²) — 0.73 at 0.1 s, 0.64 at 1 s (white noise would give 0).
    let s = sim(&straight(30_000.0, ""), None, 4);
    let mut e = Vec::new();
    let mut up = Vec::new();
    for ep in &s.gnss {
        let Some(f) = ep.fix else { continue };
        let k = s
            .truth
            .partition_point(|t| s.start_unix + t.t < ep.t_unix - 1e-9);
        let t = &s.truth[k];
        if t.speed_mps < 19.0 {
            continue;
        }
        let (de, dn) = geo::en_offset_m(
            t.lat_rad.to_degrees(),
            t.lon_rad.to_degrees(),
            t.h_m,
            f.lat_deg,
            f.lon_deg,
        );
        e.push((de, dn));
        up.push(f.h_m - t.h_m);
    }
    assert!(e.len() > 5000, "{}", e.len());
    let n = e.len() as f64;
    let mean_e = e.iter().map(|x| x.0).sum::<f64>() / n;
    let mean_n = e.iter().map(|x| x.1).sum::<f64>() / n;
    let mean_up = up.iter().sum::<f64>() / n;
    // Heading north: left is west (−east).
    assert!((-mean_e - 0.38).abs() < 0.04, "left offset {}", -mean_e);
    assert!(mean_n.abs() < 0.04, "along offset {mean_n}");
    assert!((mean_up - 1.06).abs() < 0.1, "up offset {mean_up}");
    // East and north are independent realizations of the same process: pool them.
    let ze: Vec<f64> = e.iter().map(|x| x.0 - mean_e).collect();
    let zn: Vec<f64> = e.iter().map(|x| x.1 - mean_n).collect();
    let var = (ze.iter().chain(&zn).map(|x| x * x).sum::<f64>()) / (2.0 * n);
    let corr = |lag: usize| {
        let c: f64 = [&ze, &zn]
            .iter()
            .map(|z| z.iter().zip(&z[lag..]).map(|(a, b)| a * b).sum::<f64>())
            .sum();
        c / (2.0 * (n - lag as f64)) / var
    };
    let share = 0.10f64.powi(2) / (0.10f64.powi(2) + 0.06f64.powi(2));
    for (lag, dt, tol) in [(1usize, 0.1, 0.06), (10, 1.0, 0.07), (50, 5.0, 0.1)] {
        let expect = (-dt / 7.0f64).exp() * share;
        let c = corr(lag);
        assert!(
            (c - expect).abs() < tol,
            "lag {dt} s: {c:.3} vs {expect:.3}"
        );
    }
    assert!((var.sqrt() - 0.117).abs() < 0.015, "sd {}", var.sqrt());
}

#[test]
fn can_stamps_jitter_like_the_real_logger_and_stay_in_order() {
    let s = sim(&straight(800.0, ""), None, 3);
    let frames = rav4_frames(&s);
    let mut by_id: HashMap<(String, u32), Vec<f64>> = HashMap::new();
    for f in &frames {
        by_id
            .entry((f.bus.to_string(), f.id))
            .or_default()
            .push(f.t);
    }
    // KINEMATICS (0x24) is sent every gyro record, 10 ms apart, 0.8 ms after the sample.
    let kin = &by_id[&("can0".to_string(), 0x24)];
    let t0 = s.logger_unix(0.0) + 0.0008;
    let res: Vec<f64> = kin
        .iter()
        .enumerate()
        .map(|(i, t)| t - (t0 + 0.01 * i as f64))
        .collect();
    let m = res.iter().sum::<f64>() / res.len() as f64;
    let sd = (res.iter().map(|r| (r - m).powi(2)).sum::<f64>() / res.len() as f64).sqrt();
    // The real logger: 2.9 ms around its regular grid (bench/real/measure.py).
    assert!((sd - 0.0029).abs() < 0.0004, "jitter sd {sd}");
    for ((bus, id), ts) in &by_id {
        assert!(
            ts.windows(2).all(|w| w[1] > w[0]),
            "{bus} {id:#x} stamps out of order"
        );
    }
    // The other presets keep exact transmit phases.
    let x = sim(&straight(800.0, ""), Some("automotive"), 3);
    assert_eq!(x.sensors.logger.can_jitter_s, 0.0);
    assert_eq!(x.logger_unix(0.0), x.start_unix);
}

#[test]
fn rav4_frames_carry_the_table_signs_and_toyota_checksums() {
    // A left turn (CCW) at 36 km/h, radius 40 m: yaw rate +14.3 °/s, centripetal 2.5 m/s² to
    // the left. The fixed table: YAW_RATE positive left, ACCEL_Y positive RIGHT (both measured
    // on the real drive), so mid-turn YAW_RATE ≈ +14.3 − 0.4 and ACCEL_Y ≈ −2.5.
    let text =
        "[sensors]\npreset = \"real-car\"\n[route]\ninitial_stop_s = 2.0\nfinal_stop_s = 1.0\n\
        [[route.segment]]\nkind = \"straight\"\nlength_m = 200.0\nspeed_kph = 36.0\n\
        [[route.segment]]\nkind = \"turn\"\nangle_deg = 180.0\nradius_m = 40.0\nspeed_kph = 36.0\n";
    let s = sim(text, None, 1);
    let frames = rav4_frames(&s);
    let pt = Dbc::from_file(&root().join(TOYOTA_RAV4_2017.powertrain_dbc)).unwrap();
    let kin = pt.message_by_name("KINEMATICS").unwrap();
    let (iy, ia) = (
        kin.signal_index("YAW_RATE").unwrap(),
        kin.signal_index("ACCEL_Y").unwrap(),
    );
    // Mid-turn window: where the truth curvature is at its plateau.
    let mid: Vec<f64> = s
        .truth
        .iter()
        .filter(|t| (t.kappa - 1.0 / 40.0).abs() < 1e-4 && t.speed_mps > 9.9)
        .map(|t| s.logger_unix(t.t))
        .collect();
    assert!(mid.len() > 200, "{}", mid.len());
    let (a, b) = (mid[0] + 0.5, mid[mid.len() - 1] - 0.5);
    let (mut ys, mut ls) = (Vec::new(), Vec::new());
    for f in frames
        .iter()
        .filter(|f| f.id == kin.id() && f.t > a && f.t < b)
    {
        ys.push(kin.decode_signal(iy, f.data()).unwrap().unwrap());
        ls.push(kin.decode_signal(ia, f.data()).unwrap().unwrap());
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let w = 10.0 / 40.0f64;
    assert!(
        (mean(&ys) - (w.to_degrees() - 0.40)).abs() < 0.4,
        "YAW_RATE {}",
        mean(&ys)
    );
    assert!((mean(&ls) + 10.0 * w).abs() < 0.25, "ACCEL_Y {}", mean(&ls));
    // Toyota checksum (byte sum + id + length) on SPEED and the radar tracks; it matches the
    // real car's frames too: SPEED 0B4#000000001D0B7A5E from the real log.
    assert_eq!(
        toyota_checksum(0xB4, &[0, 0, 0, 0, 0x1D, 0x0B, 0x7A, 0x5E]),
        0x5E
    );
    let checked = frames.iter().filter(|f| {
        (&*f.bus == "can0" && f.id == 0xB4) || (&*f.bus == "can1" && (0x210..0x230).contains(&f.id))
    });
    for f in checked {
        let d = f.data();
        assert_eq!(d[d.len() - 1], toyota_checksum(f.id, d), "{f:?}");
    }
    // No magnetometer/compass on a RAV4's buses; the gear frame says D.
    assert!(frames.iter().any(|f| f.id == 0x3BC));
    assert!(frames.iter().all(|f| f.id != 416 && f.id != 424));
}

/// The real drive's yaw rate, ACCEL_Y, and its truth course rate in 1 s blocks (speed > 3 m/s).
struct RealDrive {
    /// (truth CCW course rate °/s, mean YAW_RATE, v·ω_ccw m/s², mean ACCEL_Y) per block.
    blocks: Vec<(f64, f64, f64, f64)>,
    /// (truth dv/dt, g·grade, mean ACCEL_X) per block, m/s².
    lon_blocks: Vec<(f64, f64, f64)>,
    yaw_values: Vec<f64>,
    fixes: Vec<canav::gnss::GnssFix>,
    truth: Vec<canav::sim::truth::NavRow>,
}

fn real_drive() -> Option<RealDrive> {
    let dir = "fixtures/real/rav4_comma2k19";
    let d = shared_or_skip(dir)?;
    let (can, nmea, truth) = (
        d.join("rav4.candump.log"),
        d.join("rav4.nmea"),
        d.join("truth.csv"),
    );
    let pt = Dbc::from_file(&root().join(TOYOTA_RAV4_2017.powertrain_dbc)).unwrap();
    let kin = pt.message_by_name("KINEMATICS").unwrap();
    let (iy, ia) = (
        kin.signal_index("YAW_RATE").unwrap(),
        kin.signal_index("ACCEL_Y").unwrap(),
    );
    let (frames, _) = canav::bus::candump::read_candump_file(&can).unwrap();
    let mut kin_s = Vec::new();
    for f in frames
        .iter()
        .filter(|f| &*f.bus == "can0" && f.id == kin.id())
    {
        let y = kin.decode_signal(iy, f.data()).unwrap().unwrap();
        let a = kin.decode_signal(ia, f.data()).unwrap().unwrap();
        kin_s.push((f.t, y, a));
    }
    let acc = pt.message_by_name("ACCELEROMETER").unwrap();
    let ix = acc.signal_index("ACCEL_X").unwrap();
    let acc_s: Vec<(f64, f64)> = frames
        .iter()
        .filter(|f| &*f.bus == "can0" && f.id == acc.id())
        .map(|f| (f.t, acc.decode_signal(ix, f.data()).unwrap().unwrap()))
        .collect();
    let truth = read_truth_csv(&truth).unwrap();
    let (fixes, _) = read_nmea_file(&nmea, None).unwrap();
    let mut blocks = Vec::new();
    let mut lon_blocks = Vec::new();
    let t0 = truth[0].t_unix;
    let mut t = t0 + 0.5;
    while t + 1.0 < truth[truth.len() - 1].t_unix {
        let a = canav::sim::truth::interpolate(&truth, t).unwrap();
        let b = canav::sim::truth::interpolate(&truth, t + 1.0).unwrap();
        let v = 0.5 * (a.vel_e_mps.hypot(a.vel_n_mps) + b.vel_e_mps.hypot(b.vel_n_mps));
        if v > 3.0 {
            let w = -geo::wrap_180(b.azimuth_deg - a.azimuth_deg);
            let sel: Vec<&(f64, f64, f64)> =
                kin_s.iter().filter(|k| k.0 >= t && k.0 < t + 1.0).collect();
            let n = sel.len() as f64;
            let y = sel.iter().map(|k| k.1).sum::<f64>() / n;
            let l = sel.iter().map(|k| k.2).sum::<f64>() / n;
            blocks.push((w, y, v * w.to_radians(), l));
            let (va, vb) = (
                a.vel_e_mps.hypot(a.vel_n_mps),
                b.vel_e_mps.hypot(b.vel_n_mps),
            );
            let grade = (b.height_m - a.height_m) / v;
            let sel: Vec<f64> = acc_s
                .iter()
                .filter(|k| k.0 >= t && k.0 < t + 1.0)
                .map(|k| k.1)
                .collect();
            let ax = sel.iter().sum::<f64>() / sel.len() as f64;
            lon_blocks.push((vb - va, G * grade, ax));
        }
        t += 1.0;
    }
    Some(RealDrive {
        blocks,
        lon_blocks,
        yaw_values: kin_s.iter().map(|k| k.1).collect(),
        fixes,
        truth,
    })
}

/// Least squares y = c0 + c1·x1 + c2·x2 over (x1, x2, y) rows (Cramer's rule).
fn lstsq3(rows: &[(f64, f64, f64)]) -> [f64; 3] {
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for &(x1, x2, y) in rows {
        let x = [1.0, x1, x2];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += x[i] * x[j];
            }
            b[i] += x[i] * y;
        }
    }
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    std::array::from_fn(|k| {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        det(&m) / d
    })
}

fn slope_corr(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    (sxy / sxx, my - sxy / sxx * mx, sxy / (sxx * syy).sqrt())
}

#[test]
fn rav4_table_signs_hold_on_the_real_drive_requires_shared() {
    let Some(d) = real_drive() else {
        return;
    };
    let w: Vec<f64> = d.blocks.iter().map(|b| b.0).collect();
    let y: Vec<f64> = d.blocks.iter().map(|b| b.1).collect();
    let vw: Vec<f64> = d.blocks.iter().map(|b| b.2).collect();
    let l: Vec<f64> = d.blocks.iter().map(|b| b.3).collect();
    let (s, _, c) = slope_corr(&w, &y);
    // YAW_RATE follows the CCW course rate: the table's sign (+1 = left positive).
    assert!(
        s > 0.5 && c > 0.7,
        "YAW_RATE vs CCW rate: slope {s}, corr {c}"
    );
    assert_eq!(TOYOTA_RAV4_2017.yaw_rate.sign, 1.0);
    // ACCEL_Y runs against the leftward centripetal acceleration: positive to the right,
    // canav's own lateral axis, so the table's sign is +1 as well.
    let (s, _, c) = slope_corr(&vw, &l);
    assert!(s < -0.7 && c < -0.7, "ACCEL_Y vs v·ω: slope {s}, corr {c}");
    assert_eq!(TOYOTA_RAV4_2017.accel_lat.sign, 1.0);
    // ACCEL_X = c0 + c1·dv/dt + c2·g·grade (least squares over 1 s blocks): a specific force
    // has c2 = 1, a gravity-free acceleration c2 = 0 — the table and the preset say the latter.
    let c = lstsq3(&d.lon_blocks);
    assert!((c[1] - 1.0).abs() < 0.1, "ACCEL_X on dv/dt: {c:?}");
    assert!(c[2].abs() < 0.3, "ACCEL_X on g·grade: {c:?}");
    assert!(!TOYOTA_RAV4_2017.accel_lon_includes_gravity || c[2] > 0.7);
    assert_eq!(
        TOYOTA_RAV4_2017.accel_lon_includes_gravity,
        Sensors::preset(REAL_CAR).unwrap().accel.lon_gravity
    );
}

#[test]
fn real_car_preset_matches_the_real_drive_requires_shared() {
    let Some(d) = real_drive() else {
        return;
    };
    let p = Sensors::preset(REAL_CAR).unwrap();
    // Quantization grid.
    for y in &d.yaw_values {
        let k = (y - p.gyro.quant_origin_dps) / p.gyro.quant_dps;
        assert!((k - k.round()).abs() < 1e-6, "{y} off the preset's grid");
    }
    // Zero offset: mean YAW_RATE − truth CCW course rate.
    let n = d.blocks.len() as f64;
    let zero = d.blocks.iter().map(|b| b.1 - b.0).sum::<f64>() / n;
    assert!(
        (zero - p.gyro.zero_offset_dps).abs() < 0.02,
        "real zero offset {zero} vs preset {}",
        p.gyro.zero_offset_dps
    );
    // Clock: the shift of the fixes that fits the truth best.
    let (t_lo, t_hi) = (d.truth[0].t_unix + 5.0, d.truth[0].t_unix + 55.0);
    let rmse = |shift: f64| {
        let (mut s2, mut k) = (0.0, 0);
        for f in &d.fixes {
            let t = f.t_unix + shift;
            if t >= t_lo && t < t_hi {
                let r = canav::sim::truth::interpolate(&d.truth, t).unwrap();
                let (de, dn) =
                    geo::en_offset_m(r.lat_deg, r.lon_deg, r.height_m, f.lat_deg, f.lon_deg);
                s2 += de * de + dn * dn;
                k += 1;
            }
        }
        (s2 / f64::from(k)).sqrt()
    };
    let best = (-300..=300)
        .map(|ms| (rmse(f64::from(ms) * 1e-3), ms))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    let preset_ms = (p.logger.clock_offset_s * 1000.0).round() as i32;
    assert!(
        (best.1 - preset_ms).abs() <= 3,
        "real best shift {} ms vs preset {preset_ms} ms",
        best.1
    );
    // The figures: 1.55 m as stamped, 0.41 m shifted.
    assert!((rmse(0.0) - 1.55).abs() < 0.05 && (best.0 - 0.41).abs() < 0.03);
}

#[test]
fn a_receiver_preset_replaces_the_scenario_gnss_errors_and_takes_overrides() {
    // The scenario asks for a 1 Hz, 1 m receiver with multipath; the real-car preset's receiver
    // model wins, except where [sensors.gnss] overrides it. Route keys stay the scenario's.
    let text = "[sensors]\npreset = \"real-car\"\n[sensors.gnss]\ntau_s = 3.0\n\
        [gnss]\nrate_hz = 1.0\nsigma_h_m = 1.0\nmultipath_per_hour = 10.0\ngeoid_sep_m = 12.0\n\
        [[gnss.blackout]]\nstart_s = 10.0\nduration_s = 5.0\n\
        [route]\ninitial_stop_s = 2.0\nfinal_stop_s = 1.0\n\
        [[route.segment]]\nkind = \"straight\"\nlength_m = 300.0\nspeed_kph = 50.0\n";
    let s = sim(text, None, 1);
    let g = &s.scenario.gnss;
    assert_eq!((g.rate_hz, g.sigma_h_m, g.tau_s), (10.0, 0.10, 3.0));
    assert_eq!((g.multipath_per_hour, g.geoid_sep_m), (0.0, 12.0));
    assert_eq!(g.blackouts.len(), 1);
    assert_eq!(g.lever_arm_m, [-0.38, 0.0, 1.06]);
    // Presets without a receiver model refuse [sensors.gnss] with a clear error.
    let bad = text.replace("preset = \"real-car\"", "preset = \"xbow\"");
    let e = simulate(&Scenario::parse(&bad).unwrap(), None, None)
        .err()
        .expect("xbow has no receiver model");
    assert!(e.to_string().contains("sensors.gnss"), "{e}");
    // And the reference presets are untouched: no clock offset, gravity in the accelerometer.
    for p in ["xbow", "vti", "automotive"] {
        let x = Sensors::preset(p).unwrap();
        assert!(x.gnss.is_none() && x.accel.lon_gravity, "{p}");
        assert_eq!((x.logger.clock_offset_s, x.logger.can_jitter_s), (0.0, 0.0));
    }
}
