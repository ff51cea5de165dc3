//! `canav dbc`.

/// Arguments of `canav dbc`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`canav dbc` is not available in this build yet")
}
