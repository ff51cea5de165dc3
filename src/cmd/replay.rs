//! `canav replay`.

/// Arguments of `canav replay`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav replay` is not available in this build yet")
}
