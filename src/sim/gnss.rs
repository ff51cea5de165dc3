//! GNSS receiver error model: time-correlated (Gauss-Markov) position error plus white noise,
//! multipath bursts (Poisson arrivals, extra correlated error), spoofing-like position jumps,
//! real signal loss (blackouts → no-fix sentences), Doppler velocity noise, and GST sigmas
//! consistent with the simulated noise (the receiver reports its nominal error budget; during
//! a multipath burst it reports half of the extra error, as real receivers under-estimate it).

use rand::Rng;

use super::geo::{self, mat_vec, r_b_l};
use super::nmea_out::{NmeaEpoch, NmeaFix};
use super::noise::{gauss, stream, GaussMarkov};
use super::scenario::Gnss;
use super::trajectory::{TruthSample, TRUTH_HZ};

const S_GNSS: u64 = 14;

/// Simulated receiver epochs (`t_unix` filled from `start_unix`).
pub fn gnss(truth: &[TruthSample], g: &Gnss, start_unix: f64, seed: u64) -> Vec<NmeaEpoch> {
    let mut rng = stream(seed, S_GNSS);
    let dt = 1.0 / g.rate_hz;
    let stride = (TRUTH_HZ / g.rate_hz).round().max(1.0) as usize;
    let mut gm: [GaussMarkov; 3] = [
        GaussMarkov::new(g.sigma_h_m, g.tau_s, dt, &mut rng),
        GaussMarkov::new(g.sigma_h_m, g.tau_s, dt, &mut rng),
        GaussMarkov::new(g.sigma_v_m, g.tau_s, dt, &mut rng),
    ];
    let mut mp: [GaussMarkov; 2] = [
        GaussMarkov::new(g.multipath_sigma_m, 5.0, dt, &mut rng),
        GaussMarkov::new(g.multipath_sigma_m, 5.0, dt, &mut rng),
    ];
    // Multipath bursts: Poisson arrivals, exponential durations.
    let total = truth.last().map(|s| s.t).unwrap_or(0.0);
    let mut bursts = Vec::new();
    if g.multipath_per_hour > 0.0 {
        let mut t = 0.0;
        loop {
            let u: f64 = rng.gen_range(1e-12..1.0);
            t += -u.ln() * 3600.0 / g.multipath_per_hour;
            if t >= total {
                break;
            }
            let u2: f64 = rng.gen_range(1e-12..1.0);
            bursts.push((t, -u2.ln() * g.multipath_duration_s));
        }
    }
    let mut sats = g.sats_mean;
    let mut out = Vec::new();
    for s in truth.iter().step_by(stride) {
        let err = [
            gm[0].step(&mut rng),
            gm[1].step(&mut rng),
            gm[2].step(&mut rng),
        ];
        let mpv = [mp[0].step(&mut rng), mp[1].step(&mut rng)];
        sats = (sats + 0.1 * (g.sats_mean - sats) + 0.5 * gauss(&mut rng)).clamp(4.0, 20.0);
        let in_burst = bursts.iter().any(|(t0, d)| s.t >= *t0 && s.t < t0 + d);
        let blackout = g
            .blackouts
            .iter()
            .any(|w| s.t >= w.start_s && s.t < w.start_s + w.duration_s);
        let t_unix = start_unix + s.t;
        if blackout {
            out.push(NmeaEpoch {
                t_unix,
                fix: None,
                sats: rng.gen_range(0..4),
            });
            continue;
        }
        let mut de = err[0] + g.white_h_m * gauss(&mut rng);
        let mut dn = err[1] + g.white_h_m * gauss(&mut rng);
        let du = err[2] + g.white_v_m * gauss(&mut rng);
        if in_burst {
            de += mpv[0];
            dn += mpv[1];
        }
        for j in &g.jumps {
            if s.t >= j.start_s && s.t < j.start_s + j.duration_s {
                de += j.east_m;
                dn += j.north_m;
            }
        }
        // Antenna lever arm: the receiver reports the antenna, not the reference point.
        let arm = mat_vec(&r_b_l(s.azimuth, s.pitch, s.roll), g.lever_arm_m);
        let lat = s.lat_rad;
        let rm = geo::r_m(lat) + s.h_m;
        let rn = geo::r_n(lat) + s.h_m;
        let e_tot = de + arm[0];
        let n_tot = dn + arm[1];
        let lat_deg = (lat + n_tot / rm).to_degrees();
        let lon_deg = (s.lon_rad + e_tot / (rn * lat.cos())).to_degrees();
        let ve = s.vel[0] + g.vel_sigma_mps * gauss(&mut rng);
        let vn = s.vel[1] + g.vel_sigma_mps * gauss(&mut rng);
        let speed = (ve * ve + vn * vn).sqrt();
        let course = geo::wrap_360(ve.atan2(vn).to_degrees());
        let nominal_h = (g.sigma_h_m.powi(2) + g.white_h_m.powi(2)).sqrt();
        let extra = if in_burst {
            0.5 * g.multipath_sigma_m
        } else {
            0.0
        };
        let sig_h = (nominal_h * nominal_h + extra * extra).sqrt();
        let sig_v = (g.sigma_v_m.powi(2) + g.white_v_m.powi(2)).sqrt();
        let n_sats = sats.round() as u8;
        out.push(NmeaEpoch {
            t_unix,
            fix: Some(NmeaFix {
                lat_deg,
                lon_deg,
                h_m: s.h_m + du + arm[2],
                geoid_sep_m: g.geoid_sep_m,
                quality: 1,
                hdop: (0.4 + 5.0 / f64::from(n_sats)).min(9.9),
                speed_mps: speed,
                course_deg: course,
                rms_m: sig_h * std::f64::consts::SQRT_2,
                sigma_lat_m: sig_h,
                sigma_lon_m: sig_h,
                sigma_alt_m: sig_v,
            }),
            sats: n_sats,
        });
    }
    out
}
