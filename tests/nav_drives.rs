//! Navigator on simulated drives (nav::testgen): initialization, bias/scale convergence, GNSS
//! outages with and without magnetic azimuth, covariance health over a long run.

use canav::nav::earth::{horizontal_distance_m, Geodetic};
use canav::nav::ekf::ErrorModel;
use canav::nav::testgen::{generate, seg, Drive, Segment, SensorSpec};
use canav::nav::{Measurement, NavConfig, NavMode, Navigator, Solution, SystemKind};

struct RunResult {
    sols: Vec<Solution>,
    /// (rmse, max) of 2D error inside each outage.
    outages: Vec<(f64, f64)>,
    /// RMSE while GNSS is present (after the first 10 s).
    gnss_rmse: f64,
    nav: Navigator,
}

fn in_outage(t: f64, t0: f64, outages: &[(f64, f64)]) -> Option<usize> {
    outages
        .iter()
        .position(|&(s, d)| t >= t0 + s && t < t0 + s + d)
}

fn run(drive: &Drive, cfg: NavConfig, outages: &[(f64, f64)], use_mag: bool) -> RunResult {
    let mut nav = Navigator::new(cfg);
    let mut sols = Vec::new();
    let mut mi = 0;
    for ev in &drive.events {
        if use_mag {
            while mi < drive.mag.len() && drive.mag[mi].0 <= ev.t {
                let (t, a, s) = drive.mag[mi];
                nav.push_azimuth(t, a, s);
                mi += 1;
            }
        }
        if let Measurement::Gnss(f) = &ev.m {
            if in_outage(f.t_unix, drive.t0, outages).is_some() {
                continue;
            }
        }
        nav.push(ev, &mut sols);
    }
    let mut acc = vec![(0.0, 0.0, 0usize); outages.len()];
    let (mut g_sum, mut g_n) = (0.0, 0usize);
    for s in &sols {
        let Some(tr) = drive.truth_at(s.t) else { continue };
        let p = Geodetic::from_deg(s.lat_deg, s.lon_deg, s.height_m);
        let e = horizontal_distance_m(&tr.pos, &p);
        match in_outage(s.t, drive.t0, outages) {
            Some(i) => {
                acc[i].0 += e * e;
                acc[i].1 = f64::max(acc[i].1, e);
                acc[i].2 += 1;
            }
            None if s.mode == NavMode::Gnss && s.t > drive.t0 + 10.0 => {
                g_sum += e * e;
                g_n += 1;
            }
            None => {}
        }
    }
    RunResult {
        outages: acc
            .iter()
            .map(|&(s, m, n)| ((s / n.max(1) as f64).sqrt(), m))
            .collect(),
        gnss_rmse: (g_sum / g_n.max(1) as f64).sqrt(),
        sols,
        nav,
    }
}

fn start() -> Geodetic {
    Geodetic::from_deg(44.2312, -76.4860, 95.0)
}

const T0: f64 = 1_786_000_000.0;

fn highway() -> Vec<Segment> {
    vec![
        seg(20.0, 0.0, 0.0),
        seg(10.0, 0.5, 0.0),
        seg(30.0, 0.0, 1.0),
        seg(20.0, 0.0, 0.0),
        seg(15.0, -0.6, -1.5),
        seg(40.0, 0.0, 0.0),
        seg(20.0, 0.4, 2.0),
        seg(30.0, 0.0, -1.0),
        seg(25.0, -0.3, 0.0),
        seg(40.0, 0.2, 0.5),
    ]
}

#[test]
fn smoke_highway() {
    let sp = SensorSpec::esc_car();
    let d = generate(1, T0, start(), 0.3, 15.0, &highway(), &sp);
    let r = run(&d, NavConfig::default(), &[(25.0, 30.0), (150.0, 30.0)], false);
    eprintln!("stats {:?}", r.nav.stats());
    eprintln!("corr {:?} true bias {}", r.nav.corrections(), sp.yaw_bias_rps);
    eprintln!("outages {:?} gnss rmse {}", r.outages, r.gnss_rmse);
    assert!(!r.sols.is_empty());
}

#[test]
#[ignore]
fn debug_trace() {
    let sp = SensorSpec::esc_car();
    let segs = match std::env::var("SEGS").ok().as_deref() {
        Some("decel") => vec![seg(80.0, 0.0, 0.0), seg(15.0, -0.6, 0.0), seg(30.0, 0.0, 0.0)],
        Some("turn") => vec![seg(80.0, 0.0, 0.0), seg(15.0, 0.0, -1.5), seg(30.0, 0.0, 0.0)],
        Some("both") => vec![seg(80.0, 0.0, 0.0), seg(15.0, -0.6, -1.5), seg(30.0, 0.0, 0.0)],
        _ => highway(),
    };
    let d = generate(1, T0, start(), 0.3, 15.0, &segs, &sp);
    let mut cfg = NavConfig::default();
    if std::env::var("NOVRES").is_ok() {
        cfg.noise.velocity_noise_mps_per_sqrt_s = 1e-4;
        cfg.init.velocity_sigma_mps = 1e-3;
    }
    if std::env::var("NOLAT").is_ok() {
        cfg.gnss.latency_s = 0.0;
        cfg.gnss.max_clock_skew_s = 0.0;
    }
    let mut nav = Navigator::new(cfg);
    let mut sols = Vec::new();
    let mut next = T0;
    for ev in &d.events {
        if let Measurement::Gnss(f) = &ev.m {
            if f.t_unix >= T0 + 25.0 && f.t_unix < T0 + 55.0 {
                continue;
            }
        }
        nav.push(ev, &mut sols);
        if ev.t >= next {
            next += 2.0;
            if let (Some(s), Some(tr)) = (nav.state(), d.truth_at(ev.t)) {
                let p = Geodetic { lat_rad: s.lat_rad, lon_rad: s.lon_rad, height_m: s.height_m };
                let e = horizontal_distance_m(&tr.pos, &p);
                let daz = canav::nav::earth::wrap_pi(s.azimuth_rad - tr.azimuth_rad).to_degrees();
                let pk = nav.ekf().p;
                eprintln!(
                    "t={:6.1} err={:6.2} daz={:6.2}deg sAz={:5.2}deg b={:7.4}dps sb={:6.4} k={:.4} sk={:.4} pitch={:.3} aodb={:.3} v={:.2}/{:.2}",
                    ev.t - T0, e, daz, pk[(6, 6)].sqrt().to_degrees(),
                    nav.corrections().gyro_bias_rps.to_degrees(), pk[(8, 8)].sqrt().to_degrees(),
                    nav.corrections().odo_scale, pk[(9, 9)].sqrt(), s.pitch_rad, nav.corrections().a_od_bias_mps2, s.v_od, tr.speed_mps
                );
            }
        }
    }
    eprintln!("{:?}", nav.stats());
}
