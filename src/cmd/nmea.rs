//! `canav nmea`.

/// Arguments of `canav nmea`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav nmea` is not available in this build yet")
}
