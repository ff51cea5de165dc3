//! `canav run`.

/// Arguments of `canav run`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav run` is not available in this build yet")
}
