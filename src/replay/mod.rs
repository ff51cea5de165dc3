//! Offline replay: candump logs + an NMEA log through the vehicle decoder and the navigator.
//!
//! Owns the time-ordered merge of several CAN logs with the GNSS fixes, the outage masks that
//! remove GNSS in given windows (how the thesis evaluates outages), and the replay outputs
//! (`solution.csv`, `summary.json`). Deterministic: the same inputs give byte-identical
//! solutions, because nothing here reads a clock except the reported run time.

mod conventions;
mod merge;
mod output;
pub mod patch;
mod time_guard;

use std::path::PathBuf;

use serde::Serialize;

pub use conventions::{ConventionCheck, ConventionReport};
pub use merge::FrameMerger;
pub use output::{write_solution_csv, write_solution_row, SOLUTION_CSV_HEADER};
pub use time_guard::{TimeGuard, TimeGuardStats};

use crate::bus::candump::CandumpStats;
use crate::gnss::nmea::NmeaStats;
use crate::gnss::GnssFix;
use crate::nav::fusion::FusionStats;
use crate::nav::{
    CalibrationReport, Event, FusionState, Measurement, NavConfig, NavStats, Pipeline, Solution,
};
use crate::vehicle::{DecoderStats, VehicleDecoder, VehicleError, VehicleProfile};

/// A GNSS outage window: GNSS fixes with `start_unix <= t < start_unix + duration_s` are dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Outage {
    pub start_unix: f64,
    pub duration_s: f64,
}

impl Outage {
    /// Parses `START_UNIX:SECONDS`.
    pub fn parse(s: &str) -> Result<Self, ReplayError> {
        let bad = || ReplayError::Outage(s.to_string());
        let (a, b) = s.split_once(':').ok_or_else(bad)?;
        let start_unix: f64 = a.trim().parse().map_err(|_| bad())?;
        let duration_s: f64 = b.trim().parse().map_err(|_| bad())?;
        if !start_unix.is_finite() || !duration_s.is_finite() || duration_s <= 0.0 {
            return Err(bad());
        }
        Ok(Self {
            start_unix,
            duration_s,
        })
    }

    pub fn contains(&self, t: f64) -> bool {
        t >= self.start_unix && t < self.start_unix + self.duration_s
    }
}

/// Everything a replay needs.
pub struct ReplayInput {
    pub profile: VehicleProfile,
    pub can_logs: Vec<PathBuf>,
    pub nmea: Option<PathBuf>,
    pub nmea_date: Option<chrono::NaiveDate>,
    pub outages: Vec<Outage>,
    pub nav: NavConfig,
    /// Learned sensor errors and magnetometer calibration from an earlier run (or a file).
    pub initial_state: Option<FusionState>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{0}")]
    Vehicle(#[from] VehicleError),
    #[error("cannot read CAN log {path}: {source}")]
    Candump {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read NMEA log {path}: {msg}")]
    Nmea { path: PathBuf, msg: String },
    #[error("bad --outage '{0}': expected START_UNIX:SECONDS with SECONDS > 0")]
    Outage(String),
    #[error("--outage {start}:{duration} removes no GNSS: the NMEA epochs span {first:.1} to {last:.1} (unix seconds; START is a unix time, not seconds into the drive)")]
    OutageOutside {
        start: f64,
        duration: f64,
        first: f64,
        last: f64,
    },
    #[error("--outage needs GNSS to remove: give --nmea")]
    OutageWithoutGnss,
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// GNSS bookkeeping of a replay.
#[derive(Debug, Clone, Default, Serialize)]
pub struct GnssSummary {
    pub log: Option<String>,
    /// Epochs the NMEA log produced (with or without a fix).
    pub fixes_read: u64,
    /// Epochs passed to the navigator.
    pub fixes_used: u64,
    /// Epochs removed by `--outage`.
    pub fixes_in_outages: u64,
    /// First and last epoch time of the log (after the time guard), unix seconds.
    pub span_unix: Option<(f64, f64)>,
    pub nmea: Option<NmeaStats>,
    /// Epoch-time plausibility of the NMEA log: isolated bad epoch times dropped, clock steps
    /// found (the same [`TimeGuard`] as each CAN log's, see [`GNSS_JUMP_S`]).
    pub time: TimeGuardStats,
    /// Human-readable note when there is no GNSS at all.
    pub note: Option<String>,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ReplaySummary {
    pub vehicle: String,
    pub system: String,
    pub can_logs: Vec<CanLogSummary>,
    pub decoder: DecoderStats,
    pub gnss: GnssSummary,
    pub outages: Vec<Outage>,
    pub navigator: NavStats,
    /// The EKF/FOS pipeline's counters (`--system fos` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fos: Option<FusionStats>,
    /// The radar aiding (radar systems only): method, its counters, updates per aid kind.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radar: Option<crate::nav::radar::RadarSummary>,
    pub solutions: u64,
    pub conventions: ConventionReport,
    /// What the navigator learned: GNSS clock offset, corrected conventions, sensor errors.
    pub calibration: CalibrationReport,
    /// Profile changes the replay recommends (TOML lines), from `calibration`.
    pub profile_patch: Vec<String>,
    /// Wall-clock seconds the replay took (the only non-deterministic field).
    pub run_time_s: f64,
    /// Time span of the input, seconds.
    pub span_s: f64,
    /// First and last CAN frame time, unix seconds.
    pub can_span_unix: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct CanLogSummary {
    pub path: String,
    pub lines: usize,
    pub frames: usize,
    pub error_frames: usize,
    pub malformed: usize,
    /// The first malformed lines, `line N: reason`.
    pub first_malformed: Vec<String>,
    pub io_error: Option<String>,
    /// Timestamp plausibility: bad lines dropped, clock steps found (see `TimeGuard`).
    pub time: TimeGuardStats,
}

impl CanLogSummary {
    pub fn new(path: String, s: &CandumpStats, time: &TimeGuardStats) -> Self {
        Self {
            path,
            lines: s.lines,
            frames: s.frames,
            error_frames: s.error_frames,
            malformed: s.malformed,
            first_malformed: s.malformed_lines.iter().map(|m| m.to_string()).collect(),
            io_error: s.io_error.clone(),
            time: time.clone(),
        }
    }
}

/// Result of a replay.
pub struct ReplayOutput {
    pub solutions: Vec<Solution>,
    pub summary: ReplaySummary,
    /// What the navigator learned (to seed the next run, as `canav run` does across restarts).
    pub final_state: FusionState,
}

/// Receives what flows through the replay, in order (e.g. the CAN output encoder).
pub trait ReplaySink {
    /// Every event given to the navigator, just before it is given.
    fn event(&mut self, _ev: &Event) {}
    /// Every solution, as the navigator emits it.
    fn solution(&mut self, _s: &Solution) {}
}

/// A sink that ignores everything.
impl ReplaySink for () {}

/// Runs the whole pipeline. `progress(done_bytes, total_bytes)` is called now and then.
pub fn run_replay(
    input: &ReplayInput,
    sink: &mut impl ReplaySink,
    mut progress: impl FnMut(u64, u64),
) -> Result<ReplayOutput, ReplayError> {
    let started = std::time::Instant::now();
    let mut decoder = VehicleDecoder::new(&input.profile)?;
    let mut merger = FrameMerger::open(&input.can_logs)?;

    let mut gnss = GnssSummary::default();
    let fixes: Vec<GnssFix> = match &input.nmea {
        Some(path) => {
            let (fixes, stats) =
                crate::gnss::log::read_nmea_file(path, input.nmea_date).map_err(|e| {
                    ReplayError::Nmea {
                        path: path.clone(),
                        msg: e.to_string(),
                    }
                })?;
            gnss.log = Some(path.display().to_string());
            gnss.fixes_read = fixes.len() as u64;
            let (fixes, time) = guard_gnss_times(fixes);
            gnss.time = time;
            gnss.span_unix = fixes
                .first()
                .zip(fixes.last())
                .map(|(a, b)| (a.t_unix, b.t_unix));
            if let Some((first, last)) = gnss.span_unix {
                for o in &input.outages {
                    if o.start_unix > last || o.start_unix + o.duration_s <= first {
                        return Err(ReplayError::OutageOutside {
                            start: o.start_unix,
                            duration: o.duration_s,
                            first,
                            last,
                        });
                    }
                }
            }
            gnss.nmea = Some(stats);
            if fixes.is_empty() {
                gnss.note = Some(
                    "the NMEA log produced no GNSS epochs: the navigator cannot initialize".into(),
                );
            }
            fixes
        }
        None if !input.outages.is_empty() => return Err(ReplayError::OutageWithoutGnss),
        None => {
            gnss.note = Some("no GNSS input (--nmea not given): CAN is decoded, but the navigator cannot initialize without a fix, so there is no solution".into());
            Vec::new()
        }
    };

    let mut nav_cfg = input.nav.clone();
    // What the profile says about its sensors; the navigator checks it.
    nav_cfg.sensors.accel_lon_gravity = input.profile.accel_lon_gravity();
    input.profile.apply_mounting(&mut nav_cfg);
    let mut nav = Pipeline::new(nav_cfg);
    if let Some(st) = &input.initial_state {
        nav.restore(st.clone());
    }
    let mut conventions = ConventionCheck::default();
    let mut solutions = Vec::new();
    let mut events: Vec<Event> = Vec::with_capacity(64);
    let mut sols: Vec<Solution> = Vec::with_capacity(16);
    let mut fix_idx = 0usize;
    let (mut t_first, mut t_last) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut n_frames = 0u64;

    let mut feed = |ev: &Event,
                    nav: &mut Pipeline,
                    conventions: &mut ConventionCheck,
                    solutions: &mut Vec<Solution>,
                    sols: &mut Vec<Solution>| {
        conventions.observe(ev);
        sink.event(ev);
        sols.clear();
        nav.push(ev, sols);
        for s in sols.iter() {
            sink.solution(s);
        }
        solutions.append(sols);
    };

    while let Some(frame) = merger.next_frame() {
        n_frames += 1;
        t_first = t_first.min(frame.t);
        t_last = t_last.max(frame.t);
        // GNSS epochs strictly before this frame go first, so the navigator sees one
        // time-ordered stream; a fix stamped at a frame's time follows that frame, so the
        // mechanization has reached the fix's epoch when it is compared (as live, where a fix
        // waits until the CAN stream reaches it).
        while fix_idx < fixes.len() && fixes[fix_idx].t_unix < frame.t {
            let fix = &fixes[fix_idx];
            fix_idx += 1;
            if let Some(ev) = gnss_event(fix, &input.outages, &mut gnss) {
                feed(&ev, &mut nav, &mut conventions, &mut solutions, &mut sols);
            }
        }
        events.clear();
        decoder.decode(frame, &mut events);
        for ev in &events {
            feed(ev, &mut nav, &mut conventions, &mut solutions, &mut sols);
        }
        // After the frame (borrowed from the merger) is done with.
        if n_frames.is_multiple_of(65_536) {
            progress(merger.bytes_read(), merger.total_bytes());
        }
    }
    events.clear();
    decoder.finish(&mut events);
    for ev in &events {
        feed(ev, &mut nav, &mut conventions, &mut solutions, &mut sols);
    }
    // GNSS after the last CAN frame cannot be propagated by the RISS, but the fixes still
    // count as read; they are not fed so that no solution outlives the CAN data.
    progress(merger.total_bytes(), merger.total_bytes());

    let calibration = nav.navigator().calibration();
    let profile_patch = patch::recommend(&input.profile, &calibration);
    let summary = ReplaySummary {
        vehicle: input.profile.vehicle.name.clone(),
        system: input.nav.system.as_str().to_string(),
        can_logs: merger.summaries(),
        decoder: decoder.stats(),
        gnss,
        outages: input.outages.clone(),
        navigator: nav.navigator().stats().clone(),
        fos: nav.fusion_stats(),
        radar: nav.navigator().radar_summary(),
        solutions: solutions.len() as u64,
        conventions: conventions.report(),
        calibration,
        profile_patch,
        run_time_s: started.elapsed().as_secs_f64(),
        span_s: if t_last >= t_first {
            t_last - t_first
        } else {
            0.0
        },
        can_span_unix: (t_last >= t_first).then_some((t_first, t_last)),
    };
    Ok(ReplayOutput {
        solutions,
        summary,
        final_state: nav.persistent_state(),
    })
}

/// Largest forward gap between GNSS epochs accepted without confirmation, s. Receivers emit an
/// epoch every cycle even without a fix, so the log's epochs are spaced 0.05-1 s; a fix 5 s or
/// more ahead of its neighbours is a corrupt time or date unless the epochs after it agree.
pub const GNSS_JUMP_S: f64 = 5.0;
/// Epochs that must agree before a GNSS time break counts as a clock step.
pub const GNSS_CONFIRM_EPOCHS: usize = 5;

/// The NMEA log's epochs through their own [`TimeGuard`]: epoch times never go backwards
/// (the assembler closes an epoch when the time of day changes), so there is no tolerance back.
fn guard_gnss_times(fixes: Vec<GnssFix>) -> (Vec<GnssFix>, TimeGuardStats) {
    let mut guard = TimeGuard::new(0.0, GNSS_JUMP_S).with_confirm(GNSS_CONFIRM_EPOCHS);
    let mut out = Vec::with_capacity(fixes.len());
    for f in fixes {
        guard.push(f, &mut out);
    }
    guard.finish(&mut out);
    (out, guard.stats().clone())
}

fn gnss_event(fix: &GnssFix, outages: &[Outage], gnss: &mut GnssSummary) -> Option<Event> {
    if outages.iter().any(|o| o.contains(fix.t_unix)) {
        gnss.fixes_in_outages += 1;
        return None;
    }
    gnss.fixes_used += 1;
    Some(Event {
        t: fix.t_unix,
        m: Measurement::gnss(fix.clone()),
    })
}
