//! `canav nmea`: NMEA log tools.
//!
//! `canav nmea decode --log FILE [--date YYYY-MM-DD] [--format jsonl|csv]` prints one record per
//! fix (epoch with a 2D/3D fix) on stdout, streaming, and the parser statistics on stderr at
//! the end. JSON field names follow the contract (`time`, `lat`, `lon`, `alt_hae`,
//! `mode` as gpsd: 2 = 2D, 3 = 3D, ...); fields the receiver did not send are omitted. A closed
//! stdout (`| head`) ends the command quietly.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use chrono::NaiveDate;
use serde::Serialize;

use canav::gnss::{GnssFix, NmeaLogReader, NmeaStats};

/// Arguments of `canav nmea`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Decode an NMEA log into one record per fix.
    Decode(DecodeArgs),
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Format {
    Jsonl,
    Csv,
}

#[derive(clap::Args)]
struct DecodeArgs {
    /// NMEA log (one sentence per line; `#` comments skipped); `-` reads stdin.
    #[arg(long)]
    log: PathBuf,
    /// UTC date of the first epoch, for logs without RMC/ZDA (GGA only).
    #[arg(long, value_parser = parse_date)]
    date: Option<NaiveDate>,
    /// Output format: jsonl (one gpsd-style object per epoch) or csv.
    #[arg(long, value_enum, default_value = "jsonl")]
    format: Format,
    /// Reject sentences without a `*hh` checksum (accepted by default, as gpsd does).
    #[arg(long)]
    require_checksum: bool,
}

fn parse_date(s: &str) -> Result<NaiveDate, String> {
    NaiveDate::parse_from_str(s, "%Y-%m-%d").map_err(|e| format!("expected YYYY-MM-DD: {e}"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Decode(a) => decode(a),
    }
}

fn decode(a: DecodeArgs) -> anyhow::Result<()> {
    let input: Box<dyn BufRead> = if a.log.as_os_str() == "-" {
        Box::new(io::stdin().lock())
    } else {
        let f = File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
        Box::new(BufReader::new(f))
    };
    let mut reader = NmeaLogReader::new(input, a.date).require_checksum(a.require_checksum);
    let mut out = BufWriter::with_capacity(1 << 16, io::stdout().lock());
    let result = write_all(&mut reader, &mut out, a.format, &a.log);
    let stats = reader.stats().clone();
    match result.and_then(|()| out.flush().map_err(anyhow::Error::from)) {
        Err(e) if is_broken_pipe(&e) => {}
        Err(e) => return Err(e),
        Ok(()) => eprint!("{}", summary(&stats)),
    }
    Ok(())
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<io::Error>()
        .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe)
}

fn write_all(
    reader: &mut NmeaLogReader<Box<dyn BufRead + '_>>,
    out: &mut impl Write,
    format: Format,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    if let Format::Csv = format {
        writeln!(out, "{CSV_HEADER}")?;
    }
    loop {
        let fix = reader
            .next_fix()
            .with_context(|| format!("reading {}", path.display()))?;
        let Some(fix) = fix else { return Ok(()) };
        match format {
            Format::Jsonl => {
                serde_json::to_writer(&mut *out, &Record::from(&fix)).map_err(io::Error::from)?;
                out.write_all(b"\n")?;
            }
            Format::Csv => write_csv(out, &fix)?,
        }
    }
}

/// Round to `decimals` places so the JSON shows the receiver's digits, not binary noise
/// (48.117300000000004). 9 decimals of a degree is 0.1 mm, as gpsd prints.
fn round(v: f64, decimals: i32) -> f64 {
    let s = 10f64.powi(decimals);
    (v * s).round() / s
}

fn iso_time_ms(t_unix: f64) -> String {
    chrono::DateTime::from_timestamp_millis((t_unix * 1000.0).round() as i64)
        .map(|t| t.format("%Y-%m-%dT%H:%M:%S%.3fZ").to_string())
        .unwrap_or_default()
}

/// One JSON line.
#[derive(Serialize)]
struct Record {
    time: String,
    lat: f64,
    lon: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    alt_hae: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    alt_msl: Option<f64>,
    mode: u8,
    quality: u8,
    #[serde(skip_serializing_if = "Option::is_none")]
    sats: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    hdop: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    speed_mps: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    course_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    heading_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sigma_lat_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sigma_lon_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sigma_alt_m: Option<f64>,
}

impl From<&GnssFix> for Record {
    fn from(f: &GnssFix) -> Self {
        let r = |v: Option<f64>, d| v.map(|v| round(v, d));
        Record {
            time: iso_time_ms(f.t_unix),
            lat: round(f.lat_deg, 9),
            lon: round(f.lon_deg, 9),
            alt_hae: r(f.alt_hae_m, 4),
            alt_msl: r(f.alt_msl_m, 4),
            mode: f.mode as u8,
            quality: f.quality,
            sats: f.sats,
            hdop: r(f.hdop, 2),
            speed_mps: r(f.speed_mps, 4),
            course_deg: r(f.course_deg, 4),
            heading_deg: r(f.heading_deg, 4),
            sigma_lat_m: r(f.sigma_lat_m, 4),
            sigma_lon_m: r(f.sigma_lon_m, 4),
            sigma_alt_m: r(f.sigma_alt_m, 4),
        }
    }
}

const CSV_HEADER: &str = "time,t_unix,lat,lon,alt_hae,alt_msl,mode,quality,sats,hdop,speed_mps,\
course_deg,heading_deg,sigma_lat_m,sigma_lon_m,sigma_alt_m";

fn write_csv(out: &mut impl Write, f: &GnssFix) -> io::Result<()> {
    fn opt(out: &mut impl Write, v: Option<f64>, d: usize) -> io::Result<()> {
        match v {
            Some(v) => write!(out, ",{v:.d$}"),
            None => write!(out, ","),
        }
    }
    write!(
        out,
        "{},{:.3},{:.9},{:.9}",
        iso_time_ms(f.t_unix),
        f.t_unix,
        f.lat_deg,
        f.lon_deg
    )?;
    opt(out, f.alt_hae_m, 4)?;
    opt(out, f.alt_msl_m, 4)?;
    write!(out, ",{},{},", f.mode as u8, f.quality)?;
    if let Some(s) = f.sats {
        write!(out, "{s}")?;
    }
    opt(out, f.hdop, 2)?;
    opt(out, f.speed_mps, 4)?;
    opt(out, f.course_deg, 4)?;
    opt(out, f.heading_deg, 4)?;
    opt(out, f.sigma_lat_m, 4)?;
    opt(out, f.sigma_lon_m, 4)?;
    opt(out, f.sigma_alt_m, 4)?;
    writeln!(out)
}

fn summary(s: &NmeaStats) -> String {
    let mut text = format!(
        "nmea: {} lines, {} sentences ({} without checksum), {} bad checksum, {} malformed, \
         {} unsupported, {} late\n\
         nmea: {} epochs: {} fixes, {} without fix, {} undated (no RMC/ZDA date; use --date)\n",
        s.lines,
        s.sentences,
        s.missing_checksum,
        s.bad_checksum,
        s.malformed,
        s.unsupported,
        s.late,
        s.epochs,
        s.fixes,
        s.no_fix_epochs,
        s.undated_epochs
    );
    if !s.unsupported_types.is_empty() {
        let t: Vec<String> = s
            .unsupported_types
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        text += &format!("nmea: unsupported types: {}\n", t.join(", "));
    }
    for (reason, n) in &s.malformed_reasons {
        text += &format!("nmea: malformed: {reason}: {n}\n");
    }
    for m in s.first_malformed.iter().take(5) {
        text += &format!("nmea: line {}: {}\n", m.line, m.reason);
    }
    text
}
