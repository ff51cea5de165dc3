//! The real Toyota RAV4 drive (`shared/fixtures/real/rav4_comma2k19`: both CAN buses and the
//! car's u-blox NMEA) as log inputs of `canav run` at 4× real time, with the three client paths
//! running at once: `gpspipe -w` on canav's gpsd port, a real `gpsd` reading canav's NMEA TCP
//! output (read by a second `gpspipe`), and `mosquitto_sub` on a real mosquitto broker. Every
//! position each client received must be within 5 m of comma's reference pose (`truth.csv`,
//! an INS/GNSS/vision optimizer), interpolated at the position's time.

use std::time::Duration;

use canav::sim::truth::{interpolate, read_nav_csv};

use crate::clients::{
    canav_run, dist_m, free_port, gpspipe, log_config, mosquitto, mosquitto_sub, mqtt_solutions,
    real_gpsd, tmpdir, tools, tpvs, wait_port,
};
use crate::common::{root, shared_file};

const TEST: &str =
    "rav4_logs_at_4x_serve_positions_within_5m_on_gpsd_nmea_and_mqtt_requires_shared";

#[test]
fn rav4_logs_at_4x_serve_positions_within_5m_on_gpsd_nmea_and_mqtt_requires_shared() {
    let base = "fixtures/real/rav4_comma2k19";
    let files =
        ["rav4.candump.log", "rav4.nmea", "truth.csv"].map(|f| shared_file(&format!("{base}/{f}")));
    let [Some(can), Some(nmea), Some(truth)] = files else {
        let msg = format!("SKIPPED {TEST}: shared/{base} is missing");
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{msg} (CI=true)");
        }
        eprintln!("{msg}");
        return;
    };
    let Some(t) = tools(TEST, &["gpsd", "gpspipe", "mosquitto", "mosquitto_sub"]) else {
        return;
    };
    let truth = read_nav_csv(&truth).unwrap();
    let dir = tmpdir("rav4-clients");
    let (gpsd_port, nmea_port, gpsd2_port, mqtt_port) =
        (free_port(), free_port(), free_port(), free_port());
    let broker = mosquitto(&t[2], mqtt_port, &dir, "mosquitto");
    assert!(
        wait_port(mqtt_port, Duration::from_secs(10)),
        "{}",
        broker.stderr()
    );
    let sub = mosquitto_sub(&t[3], mqtt_port, &dir);
    let cfg = log_config(
        &root().join("config/vehicles/toyota_rav4_2017.toml"),
        &can,
        &nmea,
        4.0,
        &dir,
        &format!(
            "[gpsd]\nbind = \"127.0.0.1:{gpsd_port}\"\nrate_hz = 2\n\
             [nmea_out]\nbind = \"127.0.0.1:{nmea_port}\"\nrate_hz = 2\n\
             [mqtt]\nurl = \"mqtt://127.0.0.1:{mqtt_port}\"\nrate_hz = 2\n"
        ),
    );
    let started = std::time::Instant::now();
    let mut canav = canav_run(&cfg, &dir);
    assert!(
        wait_port(gpsd_port, Duration::from_secs(20)),
        "canav did not start: {}",
        canav.stderr()
    );
    let pipe = gpspipe(&t[1], gpsd_port, &dir, "gpspipe");
    let gpsd = real_gpsd(&t[0], nmea_port, gpsd2_port, &dir);
    assert!(
        wait_port(gpsd2_port, Duration::from_secs(10)),
        "{}",
        gpsd.stderr()
    );
    let pipe2 = gpspipe(&t[1], gpsd2_port, &dir, "gpspipe2");
    // The drive is 60 s: 15 s at 4x, plus start-up.
    let last_truth = truth.last().unwrap().t_unix;
    let done = |l: &[String]| tpvs(l).last().is_some_and(|p| p.t > last_truth - 3.0);
    let finished = pipe.wait_for(Duration::from_secs(60), done);
    let wall_s = started.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(800));
    assert!(canav.alive(), "canav died: {}", canav.stderr());
    let (direct, via_gpsd, mqtt) = (
        tpvs(&pipe.lines()),
        tpvs(&pipe2.lines()),
        mqtt_solutions(&sub.lines()),
    );
    drop((pipe, pipe2, gpsd, sub));
    canav.stop(Duration::from_secs(10));
    drop(broker);
    assert!(
        finished,
        "gpspipe did not reach the end of the drive: {}",
        canav.stderr()
    );

    let err = |t: f64, lat: f64, lon: f64| -> Option<f64> {
        let r = interpolate(&truth, t)?;
        Some(dist_m(r.lat_deg, r.lon_deg, lat, lon))
    };
    let mqtt_pos: Vec<(f64, f64, f64)> = mqtt
        .iter()
        .filter_map(|j| {
            Some((
                j["t"].as_f64()?,
                j["lat_deg"].as_f64()?,
                j["lon_deg"].as_f64()?,
            ))
        })
        .collect();
    let mut report = Vec::new();
    for (path, pos) in [
        (
            "gpsd protocol (gpspipe)",
            direct
                .iter()
                .map(|p| (p.t, p.lat, p.lon))
                .collect::<Vec<_>>(),
        ),
        (
            "NMEA -> real gpsd -> gpspipe",
            via_gpsd.iter().map(|p| (p.t, p.lat, p.lon)).collect(),
        ),
        ("MQTT (mosquitto_sub)", mqtt_pos),
    ] {
        let errs: Vec<f64> = pos
            .iter()
            .filter_map(|&(t, la, lo)| err(t, la, lo))
            .collect();
        let max = errs.iter().copied().fold(0.0, f64::max);
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
        report.push(format!(
            "{path}: {} positions ({} inside the truth span), max {max:.2} m, rms {rms:.2} m",
            pos.len(),
            errs.len()
        ));
        // 60 s at 2 Hz, less what start-up costs (at most a few seconds of drive).
        assert!(errs.len() >= 80, "{path}: only {} positions", errs.len());
        assert!(max < 5.0, "{path}: max error {max:.2} m");
    }
    eprintln!(
        "RAV4 at 4x ({wall_s:.1} s wall):\n  {}",
        report.join("\n  ")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
