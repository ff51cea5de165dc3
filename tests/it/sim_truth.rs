//! The simulator checked against itself: truth kinematics are self-consistent, sensor outputs
//! equal the truth-derived values within the modelled noise, and runs are deterministic.

use canav::sim::geo;
use canav::sim::output::{truth_rows, write_text_outputs};
use canav::sim::scenario::Scenario;
use canav::sim::sensors::RecordKind;
use canav::sim::{simulate, SimOutput};

fn urban(minutes: f64, extra: &str) -> Scenario {
    let text = format!(
        r#"
name = "test-urban"
seed = 5
[route]
initial_stop_s = 30.0
[route.urban_grid]
blocks = {}
{extra}
"#,
        (minutes * 3.0) as usize
    );
    Scenario::parse(&text).unwrap()
}

fn run(s: &Scenario) -> SimOutput {
    simulate(s, None, None).unwrap()
}

#[test]
fn truth_velocity_integrates_to_truth_position() {
    let sim = run(&urban(12.0, ""));
    let rows = truth_rows(&sim);
    let dur = rows.last().unwrap().t_unix - rows[0].t_unix;
    assert!(dur > 600.0, "drive too short: {dur} s");
    // Trapezoidal integration of the 10 Hz truth velocity on the ellipsoid.
    let (mut lat, mut lon, mut h) = (
        rows[0].lat_deg.to_radians(),
        rows[0].lon_deg.to_radians(),
        rows[0].height_m,
    );
    let mut worst: f64 = 0.0;
    for w in rows.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let dt = b.t_unix - a.t_unix;
        let vn = 0.5 * (a.vel_n_mps + b.vel_n_mps);
        let ve = 0.5 * (a.vel_e_mps + b.vel_e_mps);
        let vu = 0.5 * (a.vel_u_mps + b.vel_u_mps);
        lat += dt * vn / (geo::r_m(lat) + h);
        lon += dt * ve / ((geo::r_n(lat) + h) * lat.cos());
        h += dt * vu;
        let (de, dn) = geo::en_offset_m(
            b.lat_deg,
            b.lon_deg,
            b.height_m,
            lat.to_degrees(),
            lon.to_degrees(),
        );
        worst = worst.max(de.hypot(dn)).max((h - b.height_m).abs());
    }
    let dist = sim.truth.last().unwrap().dist_m;
    assert!(dist > 3000.0, "distance {dist}");
    assert!(
        worst < 0.1,
        "integrated velocity drifts {worst:.3} m from the truth position"
    );
}

#[test]
fn truth_heading_and_speed_are_consistent_with_velocity() {
    let sim = run(&urban(5.0, ""));
    for s in sim.truth.iter().filter(|s| s.speed_mps > 1.0) {
        let course = s.vel[0].atan2(s.vel[1]);
        assert!(geo::wrap_180((course - s.azimuth).to_degrees()).abs() < 1e-6);
        let sp = (s.vel[0].powi(2) + s.vel[1].powi(2) + s.vel[2].powi(2)).sqrt();
        assert!((sp - s.speed_mps).abs() < 1e-9);
    }
}

#[test]
fn ideal_gyro_and_accels_match_kinematics() {
    // Independent expectations from the truth alone (spec §2.4 with the correct signs):
    //   ω_z ≈ −dA/dt + ω_ie sin φ + v_E tan φ / (R_N + h)     (level vehicle)
    //   f_y ≈ dv/dt + g sin p,  f_x ≈ −v ω − g cos p sin r
    let sim = run(&urban(5.0, ""));
    let t = &sim.truth;
    let dt = 1.0 / 200.0;
    let mut n = 0;
    for k in 1..t.len() - 1 {
        let s = &t[k];
        let da = geo::wrap_180((t[k + 1].azimuth - t[k - 1].azimuth).to_degrees()).to_radians()
            / (2.0 * dt);
        let rn = geo::r_n(s.lat_rad) + s.h_m;
        let expect = -da + geo::OMEGA_IE * s.lat_rad.sin() + s.vel[0] * s.lat_rad.tan() / rn;
        // Pitch-rate × roll coupling (suspension) is second order; allow 0.05 °/s.
        assert!(
            (s.omega_ib_b[2] - expect).abs().to_degrees() < 0.05,
            "k {k}: {} vs {}",
            s.omega_ib_b[2],
            expect
        );
        let g = geo::gravity(s.lat_rad, s.h_m);
        let dv = (t[k + 1].speed_mps - t[k - 1].speed_mps) / (2.0 * dt);
        // Skip the cells where the planned acceleration steps (central difference straddles it).
        if (t[k + 1].accel_mps2 - t[k - 1].accel_mps2).abs() < 1e-9 {
            let fy = dv * s.pitch.cos().max(0.9) + g * s.pitch.sin();
            assert!(
                (s.f_b[1] - fy).abs() < 0.02,
                "k {k}: f_y {} vs {}",
                s.f_b[1],
                fy
            );
            n += 1;
        }
        let fx = -s.speed_mps * (-da) * s.pitch.cos() - g * s.pitch.cos() * s.roll.sin();
        assert!(
            (s.f_b[0] - fx).abs() < 0.05,
            "k {k}: f_x {} vs {}",
            s.f_b[0],
            fx
        );
    }
    assert!(n > t.len() / 2);
}

#[test]
fn gyro_output_is_truth_plus_modelled_errors() {
    let sim = run(&urban(10.0, ""));
    let g = &sim.sensors.gyro;
    let mut res = Vec::new();
    let mut k = 0;
    for r in &sim.records {
        if let RecordKind::YawAccel { yaw_dps, .. } = r.kind {
            // Gyro samples are every 200/rate truth samples.
            let s = &sim.truth[k];
            assert!((s.t - r.t).abs() < 1e-9);
            k += (200.0 / g.rate_hz) as usize;
            res.push(
                yaw_dps
                    - s.omega_ib_b[2].to_degrees() * (1.0 + sim.imu.gyro_scale)
                    - sim.imu.gyro_bias_dps,
            );
        }
    }
    let n = res.len() as f64;
    let mean = res.iter().sum::<f64>() / n;
    let sd = (res.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let arw = g.arw_dph / 60.0 * g.rate_hz.sqrt();
    // White ARW dominates the sample spread; the GM bias adds at most its σ.
    assert!(
        sd > 0.9 * arw && sd < (arw * arw + g.bias_instability_dps.powi(2)).sqrt() * 1.1,
        "sd {sd} arw {arw}"
    );
    assert!(
        mean.abs() < 4.0 * g.bias_instability_dps + 0.01,
        "mean residual {mean}"
    );
}

#[test]
fn wheel_speeds_match_ground_speed_with_scale_factor() {
    let sim = run(&urban(5.0, ""));
    let w = &sim.sensors.wheel;
    let lag = (w.latency_s * 200.0).round() as usize;
    let mut k: usize = 0;
    let stride = (200.0 / w.rate_hz) as usize;
    let mut checked = 0;
    for r in &sim.records {
        if let RecordKind::Wheels { kph, vehicle_kph } = r.kind {
            let s = &sim.truth[k.saturating_sub(lag)];
            k += stride;
            if s.speed_mps * 3.6 < 2.0 || s.kappa.abs() > 1e-6 {
                continue;
            }
            for (i, (&got, scale)) in kph.iter().zip(sim.wheel_scale).enumerate() {
                let expect = s.speed_mps * 3.6 * scale;
                assert!(
                    (got - expect).abs() < 5.0 * w.noise_kph + w.quant_kph,
                    "wheel {i}: {got} vs {expect}"
                );
            }
            assert!((vehicle_kph - 0.5 * (kph[2] + kph[3])).abs() <= w.quant_kph);
            checked += 1;
        }
    }
    assert!(checked > 1000);
}

#[test]
fn magnetometer_field_norm_after_removing_iron_is_earth_field() {
    let s = urban(
        5.0,
        "[sensors.mag]\ntrucks_per_hour = 0.0\nrails_per_hour = 0.0\n",
    );
    let sim = simulate(&s, None, None).unwrap();
    let m = &sim.sensors.mag;
    let f = sim.field.enu_ut;
    let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    // Invert the 3×3 soft-iron matrix with nalgebra.
    let si = nalgebra::Matrix3::from_row_slice(&m.soft_iron)
        .try_inverse()
        .unwrap();
    let mut n = 0;
    for (r, t) in sim
        .records
        .iter()
        .filter_map(|r| match r.kind {
            RecordKind::Mag { x_ut, y_ut, z_ut } => Some((r.t, [x_ut, y_ut, z_ut])),
            _ => None,
        })
        .map(|(t, v)| (v, t))
    {
        let k = (t * 200.0).round() as usize;
        if sim.truth[k].bridge {
            continue;
        }
        let v = si
            * nalgebra::Vector3::new(
                r[0] - m.hard_iron_ut[0],
                r[1] - m.hard_iron_ut[1],
                r[2] - m.hard_iron_ut[2],
            );
        assert!(
            (v.norm() - norm).abs() < 6.0 * m.noise_ut + 2.0 * m.quant_ut,
            "norm {} vs {norm}",
            v.norm()
        );
        n += 1;
    }
    assert!(n > 1000);
    // The Earth field of Kingston: ~53 µT total, ~72° inclination.
    assert!(norm > 45.0 && norm < 60.0, "{norm}");
}

#[test]
fn radar_lead_range_follows_time_gap_and_clutter_sits_at_r2() {
    let s = urban(
        5.0,
        "[radar]\nlead_dropout_prob = 0.0\noutlier_prob = 0.0\nroadside_per_km = 0.0\nparked_per_km = 0.0\n\
         traffic_vehicles = 0\noncoming_per_km = 0.0\nghost_prob = 0.0\nclutter_prob = 1.0\n",
    );
    let sim = simulate(&s, None, None).unwrap();
    let r = &sim.scenario.radar;
    let r2 = r.mount_height_m / (0.5 * r.beamwidth_deg.to_radians()).sin();
    let (mut lead_n, mut clutter_n) = (0, 0);
    for rec in &sim.records {
        if let RecordKind::Radar(tracks) = &rec.kind {
            let k = (rec.t * 200.0).round() as usize;
            let v = sim.truth[k].speed_mps;
            for tr in tracks {
                if tr.moving {
                    // Gap = standstill gap + τ v, τ = 1 s ± 4σ of the GM variation; straight-line
                    // distance is at most the path distance.
                    let hi =
                        r.standstill_gap_m + (r.time_gap_s + 4.0 * r.gap_variation_s) * v + 0.5;
                    assert!(
                        tr.dist_m <= hi && tr.dist_m > 0.0,
                        "lead at {} m, v {v}",
                        tr.dist_m
                    );
                    lead_n += 1;
                } else {
                    assert!(
                        (tr.dist_m - r2).abs() < 5.0 * r.range_sigma_m,
                        "clutter at {} m",
                        tr.dist_m
                    );
                    assert!((tr.rel_speed_mps + v).abs() < 5.0 * r.rel_speed_sigma_mps + 0.05);
                    clutter_n += 1;
                }
            }
        }
    }
    assert!(lead_n > 1000 && clutter_n > 1000, "{lead_n} {clutter_n}");
}

#[test]
fn gnss_errors_are_consistent_with_reported_sigmas() {
    let s = urban(30.0, "[gnss]\nmultipath_per_hour = 0.0\ntau_s = 20.0\n");
    let sim = simulate(&s, None, None).unwrap();
    let mut se = 0.0;
    let mut ss = 0.0;
    let mut n = 0.0;
    for e in &sim.gnss {
        let f = e.fix.unwrap();
        let k = (((e.t_unix - sim.start_unix) * 200.0).round() as usize).min(sim.truth.len() - 1);
        let t = &sim.truth[k];
        let (de, dn) = geo::en_offset_m(
            t.lat_rad.to_degrees(),
            t.lon_rad.to_degrees(),
            t.h_m,
            f.lat_deg,
            f.lon_deg,
        );
        se += de * de + dn * dn;
        ss += f.sigma_lat_m.powi(2) + f.sigma_lon_m.powi(2);
        n += 1.0;
    }
    let ratio = (se / ss).sqrt();
    assert!(
        ratio > 0.7 && ratio < 1.4,
        "actual/reported error ratio {ratio} over {n} epochs"
    );
}

#[test]
fn outputs_are_byte_identical_for_a_seed_and_differ_across_seeds() {
    let s = urban(3.0, "");
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    write_text_outputs(&simulate(&s, None, None).unwrap(), a.path()).unwrap();
    write_text_outputs(&simulate(&s, None, None).unwrap(), b.path()).unwrap();
    write_text_outputs(&simulate(&s, None, Some(99)).unwrap(), c.path()).unwrap();
    for f in [
        "truth.csv",
        "gnss.nmea",
        "sim.json",
        "outages.txt",
        "scenario.toml",
    ] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        assert_eq!(
            x,
            std::fs::read(b.path().join(f)).unwrap(),
            "{f} differs between identical runs"
        );
    }
    assert_ne!(
        std::fs::read(a.path().join("gnss.nmea")).unwrap(),
        std::fs::read(c.path().join("gnss.nmea")).unwrap()
    );
}

#[test]
fn nmea_log_checksums_and_blackouts() {
    let s = urban(
        3.0,
        "[[gnss.blackout]]\nstart_s = 40.0\nduration_s = 10.0\n",
    );
    let sim = simulate(&s, None, None).unwrap();
    let mut buf = Vec::new();
    canav::sim::output::write_nmea(&sim, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let mut no_fix = 0;
    for line in text.split("\r\n").filter(|l| !l.is_empty()) {
        let (body, cs) = line.strip_prefix('$').unwrap().split_once('*').unwrap();
        assert_eq!(
            u8::from_str_radix(cs, 16).unwrap(),
            canav::sim::nmea_out::checksum(body),
            "{line}"
        );
        if body.starts_with("GPGGA") && body.split(',').nth(6) == Some("0") {
            no_fix += 1;
        }
    }
    assert_eq!(no_fix, 10);
}

#[test]
fn presets_match_thesis_table_4_2_and_bad_keys_are_rejected() {
    use canav::sim::scenario::Sensors;
    let x = Sensors::preset("xbow").unwrap();
    assert_eq!(
        (
            x.gyro.rate_hz,
            x.gyro.turn_on_bias_dps,
            x.gyro.arw_dph,
            x.gyro.scale_factor
        ),
        (100.0, 2.0, 2.22, 0.01)
    );
    let v = Sensors::preset("vti").unwrap();
    assert_eq!(
        (
            v.gyro.rate_hz,
            v.gyro.turn_on_bias_dps,
            v.gyro.arw_dph,
            v.gyro.scale_factor
        ),
        (20.0, 1.5, 0.86, 0.02)
    );
    let t: toml::Table = toml::from_str("preset = \"vti\"\n[gyro]\narw_dph = 1.0\n").unwrap();
    assert_eq!(Sensors::from_table(&t, None).unwrap().gyro.arw_dph, 1.0);
    let t: toml::Table = toml::from_str("[gyro]\narw = 1.0\n").unwrap();
    assert!(Sensors::from_table(&t, None).is_err());
    let t: toml::Table = toml::from_str("preset = \"nope\"").unwrap();
    assert!(Sensors::from_table(&t, None).is_err());
    assert!(Scenario::parse("[start]\nlat_deg = 95.0\n").is_err());
    assert!(Scenario::parse("bogus = 1\n").is_err());
}

#[test]
fn compass_reads_true_azimuth_minus_declination() {
    let s = urban(
        5.0,
        "[sensors.mag]\ntrucks_per_hour = 0.0\nrails_per_hour = 0.0\n",
    );
    let sim = simulate(&s, None, None).unwrap();
    let m = &sim.sensors.mag;
    // Kingston, ON: declination about 12° west.
    assert!(sim.field.declination_deg < -10.0 && sim.field.declination_deg > -14.0);
    let mut n = 0;
    for r in &sim.records {
        if let RecordKind::Compass { heading_deg } = r.kind {
            let t = &sim.truth[(r.t * 200.0).round() as usize];
            if t.bridge {
                continue;
            }
            let expect = t.azimuth.to_degrees() - sim.field.declination_deg;
            let err = geo::wrap_180(heading_deg - expect);
            assert!(
                err.abs() < 5.0 * m.compass_noise_deg + m.compass_quant_deg,
                "{heading_deg} vs {expect}"
            );
            n += 1;
        }
    }
    assert!(n > 1000);
}
