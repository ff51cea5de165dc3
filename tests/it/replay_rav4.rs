//! The Toyota RAV4 2017 profile replayed on frames it did not write.
//!
//! `canav sim --car toyota_rav4_2017` encodes the simulator's `real-car` sensors as RAV4
//! frames through the opendbc DBCs, taking message names and axis signs from the fixed table
//! `canav::sim::car_conventions::TOYOTA_RAV4_2017` — whose signs were measured on the real RAV4
//! drive (checked again by `sim_real_car::rav4_table_signs_hold_on_the_real_drive_requires_shared`)
//! — never from `config/vehicles/toyota_rav4_2017.toml`. So a wrong sign in the profile shows
//! up here, and the replay's convention check must name it:
//! - profiles with the table's signs, and with the yaw or the lateral sign flipped, get the
//!   verdicts the table predicts;
//! - the shipped profile gets the verdict its own signs predict against the table;
//! - and the simulated twin of the real drive (`config/scenarios/real_car_highway.toml`) is not
//!   easier for canav than the real drive by more than a factor of two.

use std::path::{Path, PathBuf};
use std::process::Command;

use canav::sim::car_conventions::TOYOTA_RAV4_2017;
use canav::sim::eval::{self, Outage};
use canav::sim::scenario::Scenario;
use canav::sim::truth::{read_nav_csv, NavRow};
use canav::sim::{output, simulate};

use crate::common::{root, shared_or_skip};

const PROFILE: &str = "config/vehicles/toyota_rav4_2017.toml";

/// The shipped profile with its yaw-rate and lateral signs replaced, DBC paths made absolute.
fn profile_with_signs(dir: &Path, name: &str, yaw: Option<f64>, lat: Option<f64>) -> PathBuf {
    let text = std::fs::read_to_string(root().join(PROFILE)).unwrap();
    let mut t: toml::Table = toml::from_str(&text).unwrap();
    let base = root().join("config/vehicles");
    if let Some(toml::Value::Array(buses)) = t.get_mut("bus") {
        for b in buses {
            if let Some(toml::Value::String(p)) = b.get_mut("dbc") {
                *p = base.join(&*p).display().to_string();
            }
        }
    }
    for (key, sign) in [("yaw_rate", yaw), ("accel_lat", lat)] {
        if let (Some(s), Some(toml::Value::Table(sec))) = (sign, t.get_mut(key)) {
            sec.insert("sign".into(), toml::Value::Integer(s as i64));
        }
    }
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, toml::to_string(&t).unwrap()).unwrap();
    p
}

fn profile_sign(key: &str) -> f64 {
    let t: toml::Table =
        toml::from_str(&std::fs::read_to_string(root().join(PROFILE)).unwrap()).unwrap();
    t.get(key)
        .and_then(|s| s.get("sign"))
        .and_then(|v| v.as_integer().map(|i| i as f64).or_else(|| v.as_float()))
        .unwrap_or(1.0)
}

/// `canav replay` (default system) of one CAN log + NMEA; returns summary.json and solutions.
fn replay(
    profile: &Path,
    can: &Path,
    nmea: &Path,
    outage: Option<&Outage>,
    out: &Path,
) -> (serde_json::Value, Vec<NavRow>) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_canav"));
    cmd.arg("replay")
        .arg("--vehicle")
        .arg(profile)
        .arg("--can")
        .arg(can)
        .arg("--nmea")
        .arg(nmea)
        .arg("--out")
        .arg(out);
    if let Some(o) = outage {
        cmd.arg("--outage")
            .arg(format!("{:.6}:{}", o.start_unix, o.duration_s));
    }
    let st = cmd.output().unwrap();
    assert!(
        st.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let sols = read_nav_csv(&out.join("solution.csv")).unwrap();
    (summary, sols)
}

fn verdict(s: &serde_json::Value, key: &str) -> String {
    s["conventions"][key]["verdict"]
        .as_str()
        .unwrap_or("")
        .to_string()
}

fn expected(profile_sign: f64, table_sign: f64) -> &'static str {
    if profile_sign == table_sign {
        "consistent"
    } else {
        "inverted"
    }
}

/// A town drive with turns both ways (the convention check needs > 3 °/s course rates and
/// > 0.5 m/s² centripetal acceleration), `real-car` sensors, written as RAV4 frames.
fn turning_drive(dir: &Path) -> (PathBuf, PathBuf) {
    let mut text = String::from(
        "seed = 11\n[sensors]\npreset = \"real-car\"\n[route]\ninitial_stop_s = 1.0\nfinal_stop_s = 1.0\n",
    );
    for (i, angle) in [90.0, -90.0, 90.0, 90.0, -90.0, -90.0, 180.0, -90.0]
        .iter()
        .enumerate()
    {
        text.push_str(&format!(
            "[[route.segment]]\nkind = \"straight\"\nlength_m = {}\nspeed_kph = 40.0\n\
             [[route.segment]]\nkind = \"turn\"\nangle_deg = {angle}\nradius_m = 35.0\nspeed_kph = 30.0\n",
            150.0 + 20.0 * i as f64
        ));
    }
    let s = simulate(&Scenario::parse(&text).unwrap(), None, None).unwrap();
    output::write_text_outputs(&s, dir).unwrap();
    let can = dir.join("can.candump.log");
    output::write_can_car(&s, &TOYOTA_RAV4_2017, &root(), &can).unwrap();
    (can, dir.join("gnss.nmea"))
}

#[test]
fn rav4_replay_finds_the_signs_of_frames_encoded_from_the_fixed_table() {
    let dir = tempfile::tempdir().unwrap();
    let (can, nmea) = turning_drive(dir.path());
    let (ty, tl) = (
        TOYOTA_RAV4_2017.yaw_rate.sign,
        TOYOTA_RAV4_2017.accel_lat.sign,
    );

    // Every frame decodes through the profile; none is rejected or unknown.
    let right = profile_with_signs(dir.path(), "right", Some(ty), Some(tl));
    let (s, _) = replay(&right, &can, &nmea, None, &dir.path().join("right"));
    for (bus, b) in s["decoder"]["buses"].as_object().unwrap() {
        assert_eq!(b["unknown_id"], 0, "{bus}: {b}");
        assert!(b["rejected"].as_object().unwrap().is_empty(), "{bus}: {b}");
        assert_eq!(b["frames"], b["decoded"], "{bus}: {b}");
    }
    assert!(s["decoder"]["events"]["radar"].as_u64().unwrap_or(0) > 500);
    assert_eq!(
        verdict(&s, "yaw_rate_sign"),
        "consistent",
        "{}",
        s["conventions"]
    );
    assert_eq!(
        verdict(&s, "accel_lat_sign"),
        "consistent",
        "{}",
        s["conventions"]
    );
    let scale = s["conventions"]["yaw_rate_scale"].as_f64().unwrap();
    assert!((scale - 1.0).abs() < 0.1, "yaw scale {scale}");

    let yaw_flipped = profile_with_signs(dir.path(), "yaw", Some(-ty), Some(tl));
    let (s, _) = replay(&yaw_flipped, &can, &nmea, None, &dir.path().join("yaw"));
    assert_eq!(
        verdict(&s, "yaw_rate_sign"),
        "inverted",
        "{}",
        s["conventions"]
    );

    let lat_flipped = profile_with_signs(dir.path(), "lat", Some(ty), Some(-tl));
    let (s, _) = replay(&lat_flipped, &can, &nmea, None, &dir.path().join("lat"));
    assert_eq!(
        verdict(&s, "yaw_rate_sign"),
        "consistent",
        "{}",
        s["conventions"]
    );
    assert_eq!(
        verdict(&s, "accel_lat_sign"),
        "inverted",
        "{}",
        s["conventions"]
    );

    // The shipped profile gets the verdicts its own signs predict against the table.
    let shipped = profile_with_signs(dir.path(), "shipped", None, None);
    let (s, _) = replay(&shipped, &can, &nmea, None, &dir.path().join("shipped"));
    let (py, pl) = (profile_sign("yaw_rate"), profile_sign("accel_lat"));
    assert_eq!(
        verdict(&s, "yaw_rate_sign"),
        expected(py, ty),
        "{}",
        s["conventions"]
    );
    if py == ty {
        assert_eq!(
            verdict(&s, "accel_lat_sign"),
            expected(pl, tl),
            "{}",
            s["conventions"]
        );
    }
    if pl != tl {
        eprintln!(
            "NOTE: {PROFILE} has accel_lat sign {pl}, the real RAV4 needs {tl} (replay says {})",
            verdict(&s, "accel_lat_sign")
        );
    }
}

/// 2D RMSE of `sols` against `truth` in the window (or over the truth's span).
fn rmse(sols: &[NavRow], truth: &[NavRow], outage: Option<Outage>) -> f64 {
    let r = eval::evaluate("canav", sols, truth, outage.as_slice()).unwrap();
    match outage {
        Some(_) => r.outages[0].metrics.unwrap().rmse_2d_m,
        None => r.whole.unwrap().rmse_2d_m,
    }
}

/// (RMSE with GNSS throughout over t0+5..55 s, RMSE of the 30 s outage from t0+20 s).
fn drive_errors(can: &Path, nmea: &Path, truth_csv: &Path, out: &Path) -> (f64, f64) {
    let profile = profile_with_signs(out, "shipped", None, None);
    let truth = read_nav_csv(truth_csv).unwrap();
    let t0 = truth[0].t_unix;
    let window: Vec<NavRow> = truth
        .iter()
        .filter(|r| r.t_unix >= t0 + 5.0 && r.t_unix < t0 + 55.0)
        .cloned()
        .collect();
    let (_, sols) = replay(&profile, can, nmea, None, &out.join("gnss"));
    let gnss = rmse(&sols, &window, None);
    let o = Outage {
        start_unix: t0 + 20.0,
        duration_s: 30.0,
    };
    let (_, sols) = replay(&profile, can, nmea, Some(&o), &out.join("out20"));
    (gnss, rmse(&sols, &truth, Some(o)))
}

#[test]
fn simulated_twin_is_not_easier_than_the_real_drive_requires_shared() {
    let dir = "fixtures/real/rav4_comma2k19";
    let Some(d) = shared_or_skip(dir) else {
        return;
    };
    let (can, nmea, truth) = (
        d.join("rav4.candump.log"),
        d.join("rav4.nmea"),
        d.join("truth.csv"),
    );
    let tmp = tempfile::tempdir().unwrap();
    let real_dir = tmp.path().join("real");
    std::fs::create_dir_all(&real_dir).unwrap();
    let real = drive_errors(&can, &nmea, &truth, &real_dir);

    let sim_dir = tmp.path().join("sim");
    let st = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(["sim", "--scenario"])
        .arg(root().join("config/scenarios/real_car_highway.toml"))
        .args(["--car", "toyota_rav4_2017", "--out"])
        .arg(&sim_dir)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let twin = drive_errors(
        &sim_dir.join("can.candump.log"),
        &sim_dir.join("gnss.nmea"),
        &sim_dir.join("truth.csv"),
        &sim_dir,
    );
    eprintln!(
        "canav RMSE, GNSS throughout: real {:.2} m, twin {:.2} m; outage t0+20 s: real {:.2} m, twin {:.2} m",
        real.0, twin.0, real.1, twin.1
    );
    // Issue 8: the real-car simulation must not be better than the real drive by more than 2×.
    assert!(
        real.0 / twin.0 <= 2.0,
        "GNSS throughout: {real:?} vs {twin:?}"
    );
    assert!(real.1 / twin.1 <= 2.0, "outage: {real:?} vs {twin:?}");
}
