//! `canav dbc`: decode a candump log with a DBC file, or check a DBC file.

use std::fs::File;
use std::io::{self, BufRead, BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::Context;
use canav::aligned_reader::AlignedReader;
use canav::bus::candump::{CandumpReader, Found};
use canav::bus::plain_line::same_name;
use canav::dbc::{check, ByteOrder, Dbc, MuxRole, ValueKind};
use canav::text::decoded::{self, DecodedWriter, Row, RowError, Stamp};

/// Arguments of `canav dbc`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Decode a candump -L log: one line per frame whose id the DBC defines.
    ///
    /// jsonl: one object per line,
    /// {"t":1436509052.249713,"bus":"can0","id":464,"message":"WHEEL_SPEEDS","signals":{"WHEEL_SPEED_FL":28.86,...}}
    /// with t as in the log (6 decimals), id in decimal, signals in DBC order (only the active
    /// page of a multiplexed message); non-finite float values are null.
    ///
    /// csv: a header `t,bus,id,message,signals` then one row per frame, id in hex as candump
    /// writes it, followed by one `NAME=value` field per signal (the number of fields varies
    /// with the message), e.g. `1436509052.249713,can0,1D0,WHEEL_SPEEDS,WHEEL_SPEED_FL=28.86,...`.
    ///
    /// Frames with ids the DBC does not define, frames shorter than their message and
    /// malformed log lines are skipped and counted on stderr at the end.
    Decode(DecodeArgs),
    /// Validate a DBC file and list its messages and signals as canav compiles them
    /// (byte order, signedness, factor/offset, unit, range, multiplexing), with warnings.
    Check(CheckArgs),
}

#[derive(clap::Args)]
struct DecodeArgs {
    /// DBC file.
    #[arg(long)]
    dbc: PathBuf,
    /// candump -L log file (`-` for stdin).
    #[arg(long)]
    log: PathBuf,
    /// Only decode frames of this interface (as named in the log, e.g. can0). A line of
    /// another interface is skipped once its timestamp and interface are read, as `grep`
    /// would: it is counted, but its id and payload are not checked (a malformed one is not
    /// reported).
    #[arg(long)]
    bus: Option<String>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    format: Format,
    /// Print value-table (VAL_) names instead of numbers where the DBC has one.
    #[arg(long)]
    choices: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Format {
    Csv,
    Jsonl,
}

#[derive(clap::Args)]
struct CheckArgs {
    /// DBC file.
    file: PathBuf,
    /// Exit with an error when there are warnings.
    #[arg(long)]
    deny_warnings: bool,
    /// Only print the summary and warnings, not every signal.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Decode(a) => decode(a),
        Command::Check(a) => check_file(a),
    }
}

/// What `decode` did with the frames the reader showed it (their number is the reader's
/// `CandumpStats::frames`).
#[derive(Default)]
struct Counts {
    decoded: u64,
    unknown_id: u64,
    other_bus: u64,
    too_short: u64,
}

/// Input read size: lines are parsed inside this buffer (only one per block is copied).
const INPUT_BUFFER: usize = 1 << 18;

fn decode(args: DecodeArgs) -> anyhow::Result<()> {
    let dbc = Dbc::from_file(&args.dbc)?;
    let input: Box<dyn BufRead> = if args.log == Path::new("-") {
        Box::new(AlignedReader::with_capacity(INPUT_BUFFER, io::stdin()))
    } else {
        let f =
            File::open(&args.log).with_context(|| format!("cannot open {}", args.log.display()))?;
        Box::new(AlignedReader::with_capacity(INPUT_BUFFER, f))
    };
    let mut reader = CandumpReader::new(input);
    if let Some(bus) = &args.bus {
        reader = reader.only_interface(bus.as_bytes());
    }
    let stdout = io::stdout();
    let format = match args.format {
        Format::Jsonl => decoded::Format::Jsonl,
        Format::Csv => decoded::Format::Csv,
    };
    let mut out = DecodedWriter::new(stdout.lock(), &dbc, format, args.choices);
    let mut counts = Counts::default();
    let result = decode_stream(&dbc, &mut reader, &mut out, &args, &mut counts)
        .and_then(|()| out.finish().map(drop));
    match result {
        Ok(()) => {}
        // `| head` closed the pipe: stop quietly, the reader got what it wanted.
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => return Ok(()),
        Err(e) => return Err(e).context("writing output"),
    }
    let s = reader.stats();
    // With --bus most other-bus lines never become frames (the reader skips them at their
    // interface); the few it did parse (shapes other than candump's own) are in `frames`.
    eprintln!(
        "canav dbc decode: {} frames, {} decoded, {} unknown id (skipped), {} shorter than their message; {} on other buses (skipped); \
         {} error frames, {} malformed lines",
        (s.frames as u64).saturating_sub(counts.other_bus),
        counts.decoded,
        counts.unknown_id,
        counts.too_short,
        counts.other_bus + s.other_interface as u64,
        s.error_frames,
        s.malformed
    );
    for m in s.malformed_lines.iter().take(10) {
        eprintln!("  {m}");
    }
    if let Some(e) = &s.io_error {
        anyhow::bail!("reading {}: {e}", args.log.display());
    }
    if s.frames == 0 && s.other_interface == 0 && s.malformed > 0 {
        anyhow::bail!(
            "no CAN frames in {}: all {} non-empty lines malformed; is this a candump -L log?",
            args.log.display(),
            s.malformed
        );
    }
    Ok(())
}

fn decode_stream<R: BufRead, W: Write>(
    dbc: &Dbc,
    reader: &mut CandumpReader<R>,
    out: &mut DecodedWriter<W>,
    args: &DecodeArgs,
    counts: &mut Counts,
) -> io::Result<()> {
    let bus = args.bus.as_deref().map(str::as_bytes);
    // With `--bus` every kept frame is of that bus: its index is looked up once, not per row.
    let only_bus = bus.map(|b| out.bus(b));
    let (mut other_bus, mut unknown_id, mut decoded, mut too_short) = (0, 0, 0, 0);
    // Frames of other buses and of ids the DBC does not define are counted and dropped by
    // the reader before it builds them (most of a two-bus log); `keep` gives the kept
    // frame's message to the row writer, which runs inside the reader's loop. Both
    // closures are inlined there: no call and no spill of what they capture.
    let failed = reader.for_each_selected(
        #[inline(always)]
        |iface, id, extended| {
            if bus.is_some_and(|b| !same_name(b, iface)) {
                other_bus += 1;
                return None;
            }
            let message = dbc.message_index(id, extended);
            if message.is_none() {
                unknown_id += 1;
            }
            message
        },
        #[inline(always)]
        |message, found| {
            let written = match found {
                Found::Plain(p, _) => {
                    let (data, len) = p.data();
                    let bus = only_bus.unwrap_or_else(|| out.bus(p.iface));
                    out.row(&Row {
                        t: p.stamp_digits()
                            .map_or_else(|| Stamp::Seconds(p.t()), Stamp::Candump),
                        bus,
                        message,
                        data: data.get(..usize::from(len)).unwrap_or(&data),
                    })
                }
                Found::Frame(f) => out.frame(&f, message),
            };
            match written {
                Ok(()) => decoded += 1,
                Err(RowError::Decode(_)) => too_short += 1,
                Err(RowError::Io(e)) => return ControlFlow::Break(e),
            }
            ControlFlow::Continue(())
        },
    );
    counts.other_bus += other_bus;
    counts.unknown_id += unknown_id;
    counts.decoded += decoded;
    counts.too_short += too_short;
    failed.map_or(Ok(()), Err)
}

fn check_file(args: CheckArgs) -> anyhow::Result<()> {
    let dbc = Dbc::from_file(&args.file)?;
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let lints = check::lint(&dbc);
    match print_check(&mut out, &args, &dbc, &lints).and_then(|()| out.flush()) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => return Ok(()),
        Err(e) => return Err(e).context("writing output"),
    }
    if args.deny_warnings && !lints.is_empty() {
        anyhow::bail!("{}: {} warnings", args.file.display(), lints.len());
    }
    Ok(())
}

fn print_check(
    out: &mut impl Write,
    args: &CheckArgs,
    dbc: &Dbc,
    lints: &[check::Lint],
) -> io::Result<()> {
    let msgs = dbc.messages();
    let n_signals: usize = msgs.iter().map(|m| m.signals().len()).sum();
    let n_mux = msgs.iter().filter(|m| m.multiplexor().is_some()).count();
    let n_ext = msgs.iter().filter(|m| m.extended()).count();
    let n_fd = msgs.iter().filter(|m| m.size() > 8).count();
    writeln!(
        out,
        "{}: OK, {} messages ({n_ext} with 29-bit ids, {n_mux} multiplexed, {n_fd} longer than 8 bytes), {n_signals} signals",
        args.file.display(),
        msgs.len()
    )?;
    if !args.quiet {
        for m in msgs {
            let id = if m.extended() {
                format!("0x{:08X} (29-bit)", m.id())
            } else {
                format!("0x{:03X}", m.id())
            };
            write!(out, "\n{} id {id}, {} bytes", m.name(), m.size())?;
            if let Some(tx) = m.transmitter() {
                write!(out, ", from {tx}")?;
            }
            if let Some(i) = m.multiplexor() {
                write!(out, ", multiplexed by {}", m.signals()[i].name())?;
            }
            writeln!(out)?;
            for s in m.signals() {
                let order = match s.byte_order() {
                    ByteOrder::Intel => "intel",
                    ByteOrder::Motorola => "motorola",
                };
                let kind = match s.kind() {
                    ValueKind::Unsigned => "unsigned",
                    ValueKind::Signed => "signed",
                    ValueKind::Float32 => "float32",
                    ValueKind::Float64 => "float64",
                };
                let mux = match s.mux() {
                    MuxRole::Plain => String::new(),
                    MuxRole::Multiplexor => " mux-switch".into(),
                    MuxRole::Multiplexed(p) => format!(" page {p}"),
                };
                let encodable = match s.encodable_range() {
                    Some(r) if r == s.encode_range() => String::new(),
                    Some((lo, hi)) => format!(" (encodable [{lo}|{hi}])"),
                    None => " (nothing encodable)".into(),
                };
                write!(
                    out,
                    "  {:<28} {:>3}|{:<2} {order:<8} {kind:<8} x{} {:+} [{}|{}] \"{}\"{encodable}{mux}",
                    s.name(),
                    s.start_bit(),
                    s.size(),
                    s.factor(),
                    s.offset(),
                    s.min(),
                    s.max(),
                    s.unit()
                )?;
                if !s.value_names().is_empty() {
                    write!(out, " {} value names", s.value_names().len())?;
                }
                writeln!(out)?;
            }
        }
    }
    writeln!(out, "\n{} warnings", lints.len())?;
    for l in lints {
        writeln!(out, "  warning: {l}")?;
    }
    Ok(())
}
