//! `canav eval`.

/// Arguments of `canav eval`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav eval` is not available in this build yet")
}
