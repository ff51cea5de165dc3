//! `canav sim`.

/// Arguments of `canav sim`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav sim` is not available in this build yet")
}
