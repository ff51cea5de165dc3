//! `canav` command-line entry point. Each subcommand lives in `src/cmd/<name>.rs` with its own
//! clap `Args` and a `run` function; this file only dispatches.

#![forbid(unsafe_code)]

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
    /// Run the live gateway (SocketCAN + serial GNSS, or candump/NMEA logs in real time).
    Run(cmd::run::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// `Error: ...` plus the causes that add something: library errors often include their
/// source in their own message (`cannot read X: No such file`), and a context often names
/// what the error names already, so a cause whose text the previous line contains is left out
/// instead of being printed twice.
fn report(e: &anyhow::Error) -> String {
    let mut out = format!("Error: {e}");
    let mut prev = e.to_string();
    let mut causes = Vec::new();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !prev.contains(&c) {
            causes.push(c.clone());
        }
        prev = c;
    }
    if !causes.is_empty() {
        out.push_str("\n\nCaused by:");
        for c in causes {
            out.push_str("\n    ");
            out.push_str(&c);
        }
    }
    out
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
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

#[cfg(test)]
mod tests {
    use super::report;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read x.toml: {source}")]
    struct Outer {
        source: std::io::Error,
    }

    #[test]
    fn causes_already_in_the_message_are_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Outer { source: io }).context("loading the config");
        let r = report(&e);
        assert_eq!(r.matches("No such file").count(), 1, "{r}");
        assert_eq!(
            r,
            "Error: loading the config\n\nCaused by:\n    cannot read x.toml: No such file"
        );
    }
}
