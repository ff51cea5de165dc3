//! Writes a simulation to a directory: `truth.csv`, `gnss.nmea`, `can.candump.log`,
//! `outages.txt` (`START_UNIX:SECONDS` per line, the format of `--outage`), `sim.json` (manifest)
//! and `scenario.toml` (the effective scenario, with seed and preset as run).

use std::io::{BufWriter, Write};
use std::path::Path;

use super::geo::wrap_360;
use super::truth::{write_truth, NavRow};
use super::{SimError, SimOutput};

/// Truth output rate, Hz.
pub const TRUTH_OUT_HZ: f64 = 10.0;

fn io_err(p: &Path) -> impl Fn(std::io::Error) -> SimError + '_ {
    move |e| SimError::Io(p.display().to_string(), e)
}

/// Truth rows at [`TRUTH_OUT_HZ`].
pub fn truth_rows(sim: &SimOutput) -> Vec<NavRow> {
    let stride = (super::trajectory::TRUTH_HZ / TRUTH_OUT_HZ).round() as usize;
    sim.truth
        .iter()
        .step_by(stride)
        .map(|s| NavRow {
            t_unix: sim.logger_unix(s.t),
            lat_deg: s.lat_rad.to_degrees(),
            lon_deg: s.lon_rad.to_degrees(),
            height_m: s.h_m,
            vel_e_mps: s.vel[0],
            vel_n_mps: s.vel[1],
            vel_u_mps: s.vel[2],
            azimuth_deg: wrap_360(s.azimuth.to_degrees()),
            pitch_deg: s.pitch.to_degrees(),
            roll_deg: s.roll.to_degrees(),
            h_std_m: None,
            mode: None,
            system: None,
        })
        .collect()
}

/// Evaluation outages as (start Unix s on the logger clock, duration s).
pub fn outages_unix(sim: &SimOutput) -> Vec<(f64, f64)> {
    sim.scenario
        .outages
        .iter()
        .map(|w| (sim.logger_unix(w.start_s), w.duration_s))
        .collect()
}

/// Parses an `outages.txt` (or a `--outage` value): `START_UNIX:SECONDS`, `#` comments.
pub fn parse_outage(s: &str) -> Result<(f64, f64), SimError> {
    let bad = || SimError::Eval(format!("outage `{s}` is not START_UNIX:SECONDS"));
    let (a, b) = s.trim().split_once(':').ok_or_else(bad)?;
    let start: f64 = a.trim().parse().map_err(|_| bad())?;
    let dur: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(start.is_finite() && dur.is_finite() && dur > 0.0) {
        return Err(bad());
    }
    Ok((start, dur))
}

/// Reads an `outages.txt`.
pub fn read_outages(path: &Path) -> Result<Vec<(f64, f64)>, SimError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(parse_outage)
        .collect()
}

/// Writes the NMEA log.
pub fn write_nmea(sim: &SimOutput, w: &mut impl Write) -> std::io::Result<()> {
    let mut s = String::with_capacity(400);
    for e in &sim.gnss {
        s.clear();
        super::nmea_out::write_epoch(e, &mut s);
        w.write_all(s.as_bytes())?;
    }
    Ok(())
}

/// Writes everything except the CAN log into `dir` (created if needed).
pub fn write_text_outputs(sim: &SimOutput, dir: &Path) -> Result<(), SimError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let p = dir.join("truth.csv");
    let mut w = BufWriter::new(std::fs::File::create(&p).map_err(io_err(&p))?);
    write_truth(&mut w, &truth_rows(sim))
        .and_then(|_| w.flush())
        .map_err(io_err(&p))?;

    let p = dir.join("gnss.nmea");
    let mut w = BufWriter::new(std::fs::File::create(&p).map_err(io_err(&p))?);
    write_nmea(sim, &mut w)
        .and_then(|_| w.flush())
        .map_err(io_err(&p))?;

    let p = dir.join("outages.txt");
    let mut txt =
        String::from("# Evaluation outages of this drive: START_UNIX:SECONDS (pass as --outage)\n");
    for (s, d) in outages_unix(sim) {
        txt.push_str(&format!("{s:.3}:{d}\n"));
    }
    std::fs::write(&p, txt).map_err(io_err(&p))?;

    let p = dir.join("scenario.toml");
    let text =
        toml::to_string_pretty(&sim.scenario).map_err(|e| SimError::Scenario(e.to_string()))?;
    std::fs::write(&p, text).map_err(io_err(&p))?;

    let p = dir.join("sim.json");
    let end = sim.truth.last().map(|s| s.t).unwrap_or(0.0);
    let dist = sim.truth.last().map(|s| s.dist_m).unwrap_or(0.0);
    let manifest = serde_json::json!({
        "scenario": sim.scenario.name,
        "seed": sim.scenario.seed,
        "preset": sim.sensors.preset,
        "start_unix": sim.start_unix,
        "clock": {
            "logger_minus_gnss_s": sim.sensors.logger.clock_offset_s,
            "can_jitter_s": sim.sensors.logger.can_jitter_s,
            "note": "CAN, truth.csv and outages are stamped with the logger clock, NMEA with GNSS time",
        },
        "duration_s": end,
        "distance_m": dist,
        "outages": outages_unix(sim).iter().map(|(s, d)| serde_json::json!({"start_unix": s, "duration_s": d})).collect::<Vec<_>>(),
        "blackouts": sim.scenario.gnss.blackouts.iter().map(|w| serde_json::json!({"start_unix": sim.logger_unix(w.start_s), "duration_s": w.duration_s})).collect::<Vec<_>>(),
        "earth_field": {
            "enu_ut": sim.field.enu_ut,
            "declination_deg": sim.field.declination_deg,
            "wmm_year": sim.field.model_year,
        },
        "sensors": sim.sensors,
        "drawn": {
            "imu": sim.imu,
            "wheel_scale": sim.wheel_scale,
        },
        "radar_ground_clutter_range_m": sim.scenario.radar.mount_height_m / (0.5 * sim.scenario.radar.beamwidth_deg.to_radians()).sin(),
        "files": ["can.candump.log", "gnss.nmea", "truth.csv", "outages.txt", "scenario.toml", "sim.json"],
    });
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&manifest).unwrap_or_default(),
    )
    .map_err(io_err(&p))?;
    Ok(())
}

/// Writes the CAN log, encoding every record through the DBC at `dbc`; returns the frame count.
pub fn write_can(sim: &SimOutput, dbc: &Path, path: &Path) -> Result<usize, SimError> {
    let dbc = crate::dbc::Dbc::from_file(dbc)
        .map_err(|e| SimError::Dbc(format!("{}: {e}", dbc.display())))?;
    let mut w = BufWriter::new(std::fs::File::create(path).map_err(io_err(path))?);
    let n = super::can_out::write_candump(
        &sim.records,
        sim.logger_unix(0.0),
        &dbc,
        sim.stamping(),
        &mut w,
    )?;
    w.flush().map_err(io_err(path))?;
    Ok(n)
}

/// Writes the CAN log as the frames of a real car (`car_conventions`), its DBCs read from the
/// repository root `root`; returns the frame count.
pub fn write_can_car(
    sim: &SimOutput,
    car: &super::car_conventions::CarTable,
    root: &Path,
    path: &Path,
) -> Result<usize, SimError> {
    let dbcs = super::can_car::load_dbcs(car, root)?;
    let mut w = BufWriter::new(std::fs::File::create(path).map_err(io_err(path))?);
    let n = super::can_car::write_candump_car(
        &sim.records,
        sim.logger_unix(0.0),
        car,
        &dbcs,
        sim.stamping(),
        &mut w,
    )?;
    w.flush().map_err(io_err(path))?;
    Ok(n)
}
