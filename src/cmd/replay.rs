//! `canav replay`: candump + NMEA logs through the navigator, as fast as the machine allows.
//!
//! Writes `solution.csv`, `summary.json` and `nav_state.json` (what the navigator learned).
//! With no arguments it replays the bundled sample drive (`data/sample/`) with both
//! RISS/GNSS and Mag/RISS/GNSS and prints the evaluation table against its truth.

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use canav::nav::{FusionState, NavConfig, SystemKind};
use canav::replay::{run_replay, write_solution_csv, Outage, ReplayInput, ReplayOutput};
use canav::vehicle::VehicleProfile;

/// Arguments of `canav replay`. Without --vehicle/--can/--nmea it runs the demo: the bundled
/// sample drive with both systems, evaluated against its truth (table on stdout, plots in
/// `<out>/plots`).
#[derive(clap::Args)]
pub struct Args {
    /// Vehicle profile (TOML), e.g. config/vehicles/toyota_rav4_2017.toml.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// candump -L log; repeat for several buses/files (merged by timestamp).
    #[arg(long = "can")]
    pub can: Vec<PathBuf>,
    /// NMEA 0183 log of the GNSS receiver (fix epochs must be on the CAN log's UTC clock).
    #[arg(long)]
    pub nmea: Option<PathBuf>,
    /// Date for GGA-only NMEA logs (YYYY-MM-DD); RMC sentences supply it otherwise.
    #[arg(long)]
    pub date: Option<chrono::NaiveDate>,
    /// Integrated system: auto (default: `system` of --nav-config if it names one, else every
    /// aiding sensor the vehicle profile has: mag- with a magnetometer or compass, rad- with an
    /// ACC radar) | riss-gnss | mag-riss-gnss | rad-riss-gnss | mag-rad-riss-gnss (radar
    /// aiding, see --radar-method) | fos (the decentralized EKF/FOS pipeline, spec §6.5: by
    /// default EKF1 with every aiding sensor and a FOS model of its dead-reckoning drift learnt
    /// on shadow outages; `[fos] anchor = "once"` is the thesis's EKF1 Mag/RISS/GNSS + EKF2
    /// Mag/Rad/RISS; `[fos]` in --nav-config tunes it).
    #[arg(long, default_value = "auto")]
    pub system: String,
    /// Radar method of rad-riss-gnss / mag-rad-riss-gnss: doppler (stationary-object Doppler
    /// speed and landmark heading changes) or thesis (spec §5.2-5.5: in-lane lead, ACC
    /// separation-time distance, lever arm, position updates in outages).
    /// Overrides `[radar] method` of --nav-config.
    #[arg(long)]
    pub radar_method: Option<String>,
    /// Remove GNSS in a window, START_UNIX:SECONDS (repeatable).
    #[arg(long = "outage")]
    pub outages: Vec<String>,
    /// Navigator tuning (TOML with NavConfig fields); --system overrides its `system`.
    #[arg(long)]
    pub nav_config: Option<PathBuf>,
    /// Output directory (default out/replay; the demo: out/sample): solution.csv, summary.json
    /// (counters, rejected updates, sign checks) and nav_state.json (learned gyro bias,
    /// odometer scale, magnetometer calibration: what --state-in reads).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write canav's CAN output frames (dbc/canav.dbc) to this candump log.
    #[arg(long)]
    pub can_out: Option<PathBuf>,
    /// Start from a saved navigator state (JSON: gyro bias, odometer scale, magnetometer
    /// calibration; with `fos` also EKF2's and the FOS model), e.g. the `nav_state.json` of an
    /// earlier replay or of `canav run`.
    #[arg(long)]
    pub state_in: Option<PathBuf>,
    /// Batch: replay many drives instead of --can/--nmea (repeatable). Each is a drive
    /// directory (its `*.log` candump files and at most one `*.nmea`), a directory of drive
    /// directories, or a text file listing drive directories. Outputs go to
    /// `<out>/<drive>/`, a summary table across drives to stdout and `<out>/drives.csv`.
    #[arg(long = "drives", conflicts_with_all = ["can", "nmea", "outages", "can_out"])]
    pub drives: Vec<PathBuf>,
    /// Batch: drives replayed at once, one per thread (default: the number of cores).
    #[arg(long, requires = "drives")]
    pub jobs: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    if !args.drives.is_empty() {
        return batch(args);
    }
    if args.vehicle.is_none() && args.can.is_empty() && args.nmea.is_none() {
        return demo(args.out.as_deref());
    }
    if args.vehicle.is_none() {
        bail!("--vehicle PROFILE.toml is required (or give no arguments for the demo)")
    }
    if args.can.is_empty() {
        bail!("at least one --can CANDUMP log is required");
    }
    let (profile, nav, initial_state) = shared_settings(&args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/replay"));
    let outages = args
        .outages
        .iter()
        .map(|s| Outage::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let input = ReplayInput {
        profile,
        can_logs: args.can.clone(),
        nmea: args.nmea.clone(),
        nmea_date: args.date,
        outages,
        nav,
        initial_state,
    };
    let result = replay_to_dir(&input, &out, args.can_out.as_deref())?;
    print_summary(&result, &out);
    nothing_useful(&result.summary)
}

/// The replay ran but produced nothing anyone could use: say why and exit non-zero (the
/// outputs, summary.json included, are still written for diagnosis).
fn nothing_useful(s: &canav::replay::ReplaySummary) -> Result<()> {
    for log in &s.can_logs {
        if let Some(e) = &log.io_error {
            bail!("reading CAN log {}: {e}", log.path);
        }
    }
    if s.can_logs.iter().all(|l| l.frames == 0) {
        let lines: usize = s.can_logs.iter().map(|l| l.lines).sum();
        let malformed: usize = s.can_logs.iter().map(|l| l.malformed).sum();
        let first = s
            .can_logs
            .iter()
            .find_map(|l| l.first_malformed.first())
            .map(|m| format!(" (first: {m})"))
            .unwrap_or_default();
        bail!(
            "no CAN frames in the --can log(s): {lines} lines, {malformed} malformed{first}; is this a candump -L log?"
        );
    }
    if s.solutions > 0 || s.gnss.log.is_none() {
        // Without --nmea, decoding alone is the expected outcome (the note says so).
        return Ok(());
    }
    let why = match (s.gnss.span_unix, s.can_span_unix) {
        _ if s.gnss.fixes_read == 0 => "the NMEA log produced no GNSS epochs".to_string(),
        (Some((g0, g1)), Some((c0, c1))) if g1 < c0 || g0 > c1 => {
            let offset = g0 - c0;
            let days = (offset / 86_400.0).round();
            let hint = if days != 0.0 && (offset - days * 86_400.0).abs() < 3_600.0 {
                format!(
                    " — about {days:+} day(s): a wrong --date, or an RMC date the receiver got wrong?"
                )
            } else {
                " — the GNSS and CAN loggers are not on one clock".to_string()
            };
            format!(
                "the GNSS epochs ({g0:.1}..{g1:.1}) do not overlap the CAN log ({c0:.1}..{c1:.1}): GNSS is {offset:+.1} s off{hint}"
            )
        }
        _ => format!(
            "the navigator never initialized ({} of {} GNSS epochs used; it needs a valid fix while moving faster than init.min_speed_mps)",
            s.gnss.fixes_used, s.gnss.fixes_read
        ),
    };
    bail!("no solution: {why}")
}

/// The --nav-config file (or the defaults) and the system it names, if it names one.
fn load_nav_config(path: Option<&Path>) -> Result<(NavConfig, Option<SystemKind>)> {
    match path {
        None => Ok((NavConfig::default(), None)),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let bad = || format!("{} is not a valid navigator config", p.display());
            let table: toml::Table = toml::from_str(&text).with_context(bad)?;
            let (c, system) = NavConfig::from_table_with_system_choice(table).with_context(bad)?;
            c.validate().with_context(bad)?;
            Ok((c, system))
        }
    }
}

/// Settings shared by every drive of a batch: profile, system, tuning, saved state.
fn shared_settings(args: &Args) -> Result<(VehicleProfile, NavConfig, Option<FusionState>)> {
    let Some(vehicle) = &args.vehicle else {
        bail!("--vehicle PROFILE.toml is required (or give no arguments for the demo)")
    };
    let profile = VehicleProfile::from_file(vehicle)?;
    let (mut nav, configured) = load_nav_config(args.nav_config.as_deref())?;
    nav.system = match args.system.as_str() {
        "auto" => configured.unwrap_or_else(|| profile.default_system()),
        s => SystemKind::parse(s).with_context(|| {
            format!("unknown --system '{s}' (auto | riss-gnss | mag-riss-gnss | rad-riss-gnss | mag-rad-riss-gnss | fos)")
        })?,
    };
    let system = nav.system;
    if let Some(m) = &args.radar_method {
        nav.radar.method = canav::nav::radar::RadarMethod::parse(m)
            .with_context(|| format!("unknown --radar-method '{m}' (doppler | thesis)"))?;
        if !nav.uses_radar() {
            bail!(
                "--radar-method needs a radar system (rad-riss-gnss or mag-rad-riss-gnss), not {}",
                system.as_str()
            );
        }
    }
    nav.validate()?;
    let initial_state = match &args.state_in {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            let st = canav::service::state::parse_nav_state(&bytes)
                .map_err(|e| anyhow::anyhow!("--state-in {}: {e}", p.display()))?;
            Some(st)
        }
        None => None,
    };
    Ok((profile, nav, initial_state))
}

/// `--drives`: every drive replayed with the same settings, `--jobs` at a time.
fn batch(args: Args) -> Result<()> {
    let (profile, nav, initial_state) = shared_settings(&args)?;
    let drives = super::replay_batch::find_drives(&args.drives)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/replay"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let jobs = match args.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    eprintln!(
        "canav replay: {} drives, {} at a time -> {}",
        drives.len(),
        jobs.min(drives.len()),
        out.display()
    );
    let started = std::time::Instant::now();
    let make_input = |d: &super::replay_batch::Drive| -> Result<ReplayInput> {
        Ok(ReplayInput {
            profile: profile.clone(),
            can_logs: d.can_logs.clone(),
            nmea: d.nmea.clone(),
            nmea_date: args.date,
            outages: Vec::new(),
            nav: nav.clone(),
            initial_state: initial_state.clone(),
        })
    };
    let rows = super::replay_batch::run_batch(&drives, jobs, &out, &make_input);
    let (table, csv) = super::replay_batch::format_rows(
        &rows,
        started.elapsed().as_secs_f64(),
        jobs.min(drives.len()),
    );
    let csv_path = out.join("drives.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    print!("{table}");
    let failed = rows.iter().filter(|r| r.result.is_err()).count();
    if failed > 0 {
        bail!("{failed} of {} drives failed (see the table)", rows.len());
    }
    Ok(())
}

/// One replay without a progress bar (for batches), outputs written into `out`.
pub fn replay_quiet(input: &ReplayInput, out: &Path) -> Result<ReplayOutput> {
    replay_to_dir_with(input, out, None, false)
}

/// Runs one replay with a progress bar on a terminal and writes the outputs into `out`.
pub fn replay_to_dir(
    input: &ReplayInput,
    out: &Path,
    can_out: Option<&Path>,
) -> Result<ReplayOutput> {
    replay_to_dir_with(input, out, can_out, true)
}

fn replay_to_dir_with(
    input: &ReplayInput,
    out: &Path,
    can_out: Option<&Path>,
    progress_bar: bool,
) -> Result<ReplayOutput> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = (progress_bar && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} replay [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut can_writer = CanOutSink(match can_out {
        Some(p) => Some(CanOutWriter::create(p)?),
        None => None,
    });
    let result = run_replay(input, &mut can_writer, |done, total| {
        if let Some(b) = &bar {
            b.set_length(total.max(1));
            b.set_position(done);
        }
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(w) = can_writer.0 {
        w.finish()?;
    }
    let csv_path = out.join("solution.csv");
    let mut w = BufWriter::new(
        File::create(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?,
    );
    write_solution_csv(&mut w, &result.solutions)?;
    w.flush()?;
    let summary_path = out.join("summary.json");
    let json = serde_json::to_string_pretty(&result.summary)?;
    std::fs::write(&summary_path, json + "\n")
        .with_context(|| format!("writing {}", summary_path.display()))?;
    let state_path = out.join("nav_state.json");
    match result.final_state.validate() {
        Ok(()) => {
            let state = serde_json::to_string_pretty(&result.final_state)?;
            std::fs::write(&state_path, state + "\n")
                .with_context(|| format!("writing {}", state_path.display()))?;
        }
        Err(e) => {
            // Never a file that --state-in would refuse; no stale one from an earlier run either.
            let _ = std::fs::remove_file(&state_path);
            eprintln!("warning: {} not written: {e}", state_path.display());
        }
    }
    Ok(result)
}

fn print_summary(r: &ReplayOutput, out: &Path) {
    let s = &r.summary;
    for log in &s.can_logs {
        let t = &log.time;
        eprintln!(
            "{}: {} lines, {} frames, {} error frames, {} malformed{}, {} bad timestamps dropped, {} clock steps ({} frames re-stamped)",
            log.path,
            log.lines,
            log.frames,
            log.error_frames,
            log.malformed,
            log.first_malformed
                .first()
                .map(|m| format!(" (first: {m})"))
                .unwrap_or_default(),
            t.bad_timestamps,
            t.clock_steps,
            t.restamped
        );
        if let Some(e) = &log.io_error {
            eprintln!("{}: read error: {e}", log.path);
        }
    }
    for (bus, b) in &s.decoder.buses {
        let rejected: u64 = b.rejected.values().sum();
        eprintln!(
            "{bus}: {} frames, {} decoded, {} unknown id, {rejected} rejected",
            b.frames, b.decoded, b.unknown_id
        );
    }
    if s.decoder.unknown_bus_frames > 0 {
        eprintln!(
            "{} frames on buses the profile does not declare",
            s.decoder.unknown_bus_frames
        );
    }
    if let Some(note) = &s.gnss.note {
        eprintln!("GNSS: {note}");
    } else {
        eprintln!(
            "GNSS: {} epochs read, {} used, {} removed by outages",
            s.gnss.fixes_read, s.gnss.fixes_used, s.gnss.fixes_in_outages
        );
    }
    if let Some(n) = &s.gnss.nmea {
        let t = &s.gnss.time;
        eprintln!(
            "NMEA: {} lines, {} sentences, {} malformed, {} bad checksum, {} late (out of order), {} bad epoch times dropped, {} clock steps ({} epochs re-stamped)",
            n.lines, n.sentences, n.malformed, n.bad_checksum, n.late, t.bad_timestamps, t.clock_steps, t.restamped
        );
    }
    eprintln!(
        "navigator: {} events, {} out of order, {} time restarts",
        s.navigator.events, s.navigator.out_of_order, s.navigator.time_restarts
    );
    let ig = &s.navigator.integrity;
    for e in &ig.events {
        eprintln!("warning: integrity at t={:.1}: {}", e.t, e.detail);
    }
    if ig.events_total > ig.events.len() as u64 {
        eprintln!(
            "warning: integrity: {} more events (summary.json navigator.integrity)",
            ig.events_total - ig.events.len() as u64
        );
    }
    for (bus, b) in &s.decoder.buses {
        if b.frames >= 100 && b.routed == 0 {
            eprintln!(
                "warning: {bus}: none of the profile's messages decoded in {} frames ({:.0} % unknown ids): wrong DBC for this bus, or the interfaces are swapped",
                b.frames,
                100.0 * b.unknown_id as f64 / b.frames as f64
            );
        }
        for (msg, c) in &b.checks {
            if c.checksum_failed + c.counter_dropped > 0 {
                eprintln!(
                    "warning: {bus} {msg}: {} frames failed the checksum, {} dropped for a broken counter ({} counter jumps, {} passed)",
                    c.checksum_failed, c.counter_dropped, c.counter_jumps, c.passed
                );
            }
        }
    }
    let c = &s.calibration;
    eprintln!(
        "GNSS clock offset: {:+.1} ms ± {:.1} ms ({:?}, {} fix pairs)",
        c.clock_offset.offset_s * 1e3,
        c.clock_offset.sigma_s * 1e3,
        c.clock_offset.source,
        c.clock_offset.pairs
    );
    for w in &c.conventions.warnings {
        eprintln!("warning: {w}");
    }
    if !s.profile_patch.is_empty() {
        eprintln!("recommended profile patch (also in summary.json \"profile_patch\"):");
        for line in &s.profile_patch {
            eprintln!("  {line}");
        }
    }
    eprintln!(
        "{} solutions ({}) in {:.2} s -> {}",
        s.solutions,
        s.system,
        s.run_time_s,
        out.display()
    );
}

/// Writes canav's own output frames (the same ones `canav run` transmits) to a candump log.
struct CanOutWriter {
    path: PathBuf,
    w: BufWriter<File>,
    out: canav::canout::CanOutput,
    frames: Vec<canav::bus::CanFrame>,
    error: Option<std::io::Error>,
}

impl CanOutWriter {
    fn create(path: &Path) -> Result<Self> {
        let dbc_path = repo_file("dbc/canav.dbc");
        let dbc = canav::dbc::Dbc::from_file(&dbc_path)
            .with_context(|| format!("loading {} for --can-out", dbc_path.display()))?;
        let out = canav::canout::CanOutput::new(dbc, canav::canout::CanOutConfig::default())?;
        let w = BufWriter::new(
            File::create(path).with_context(|| format!("creating {}", path.display()))?,
        );
        Ok(Self {
            path: path.to_path_buf(),
            w,
            out,
            frames: Vec::new(),
            error: None,
        })
    }
}

/// The replay's sink: the optional CAN output.
struct CanOutSink(Option<CanOutWriter>);

impl canav::replay::ReplaySink for CanOutSink {
    fn event(&mut self, ev: &canav::nav::Event) {
        if let Some(w) = &mut self.0 {
            w.out.observe(ev);
        }
    }

    fn solution(&mut self, s: &canav::nav::Solution) {
        let Some(w) = &mut self.0 else { return };
        w.frames.clear();
        w.out.push(s, &mut w.frames);
        let (frames, writer, error) = (&w.frames, &mut w.w, &mut w.error);
        for f in frames {
            if error.is_none() {
                if let Err(e) = canav::bus::candump::write_frame(writer, f) {
                    *error = Some(e);
                }
            }
        }
    }
}

impl CanOutWriter {
    fn finish(mut self) -> Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e).with_context(|| format!("writing {}", self.path.display()));
        }
        self.w
            .flush()
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

/// The README demo: the bundled sample drive with both systems, evaluated against its truth.
fn demo(out: Option<&Path>) -> Result<()> {
    let root = sample_root()?;
    let sample = root.join("data/sample");
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("out/sample"));
    let profile = VehicleProfile::from_file(&root.join("config/vehicles/reference.toml"))?;
    let outages = canav::sim::eval::read_outages(&sample)?;
    eprintln!(
        "canav demo: replaying the bundled sample drive ({}), outages: {}",
        sample.display(),
        outages.len()
    );
    let mut solutions = Vec::new();
    for system in [SystemKind::RissGnss, SystemKind::MagRissGnss] {
        let nav = NavConfig {
            system,
            ..NavConfig::default()
        };
        let input = ReplayInput {
            profile: profile.clone(),
            can_logs: vec![sample.join("can.candump.log")],
            nmea: Some(sample.join("gnss.nmea")),
            nmea_date: None,
            outages: outages
                .iter()
                .map(|o| Outage {
                    start_unix: o.start_unix,
                    duration_s: o.duration_s,
                })
                .collect(),
            nav,
            initial_state: None,
        };
        let dir = out.join(system.as_str());
        let r = replay_to_dir(&input, &dir, None)?;
        print_summary(&r, &dir);
        solutions.push((system.as_str().to_string(), r.solutions));
    }
    let truth = canav::sim::eval::read_truth_csv(&sample.join("truth.csv"))?;
    let report = canav::sim::eval::evaluate_many(&solutions, &truth, &outages);
    let rows: Vec<(String, Vec<canav::sim::truth::NavRow>)> = solutions
        .iter()
        .map(|(name, sols)| (name.clone(), canav::sim::eval::solution_rows(sols)))
        .collect();
    let plots = out.join("plots");
    for f in canav::sim::plot::plot_all(&plots, &truth, &rows, &report, &outages)? {
        eprintln!("wrote {}", f.display());
    }
    print!("{}", canav::sim::eval::format_table(&report));
    Ok(())
}

/// A repository file: relative to the current directory when it exists there, else to the
/// source tree canav was built from.
fn repo_file(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        here
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
    }
}

/// The repository root: the current directory when it holds the sample, else the build's.
fn sample_root() -> Result<PathBuf> {
    for root in [
        PathBuf::from("."),
        PathBuf::from(env!("CARGO_MANIFEST_DIR")),
    ] {
        if root.join("data/sample/can.candump.log").exists() {
            return Ok(root);
        }
    }
    bail!("the bundled sample drive (data/sample/) was not found; run from the repository root")
}
