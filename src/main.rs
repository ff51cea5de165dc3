//! `canav` command-line entry point. Each subcommand lives in `src/cmd/<name>.rs` with its own
//! clap `Args` and a `run` function; this file only dispatches.

mod cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "canav",
    version,
    about = "Navigation gateway for road vehicles: CAN + GNSS -> RISS/EKF"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// DBC tools: decode a candump log, check a DBC file.
    Dbc(cmd::dbc::Args),
    /// NMEA tools: decode an NMEA log into fixes.
    Nmea(cmd::nmea::Args),
    /// Replay candump + NMEA logs through the navigator (no arguments: the bundled sample drive).
    Replay(cmd::replay::Args),
    /// Simulate a drive: CAN log, NMEA log and truth from a scenario file.
    Sim(cmd::sim::Args),
    /// Evaluate solutions against truth, per outage.
    Eval(cmd::eval::Args),
    /// Fast Orthogonal Search system identification on CSV columns.
    Fos(cmd::fos::Args),
    /// Run the live gateway on SocketCAN + serial GNSS.
    Run(cmd::run::Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Dbc(a) => cmd::dbc::run(a),
        Command::Nmea(a) => cmd::nmea::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Fos(a) => cmd::fos::run(a),
        Command::Run(a) => cmd::run::run(a),
    }
}
