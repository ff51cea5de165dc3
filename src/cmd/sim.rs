//! `canav sim`: run a scenario and write the simulated drive.

use std::path::PathBuf;

use anyhow::Context;
use canav::sim::{output, scenario::Scenario, simulate};

/// Arguments of `canav sim`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (config/scenarios/NAME.toml).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the sensor preset (xbow, vti, automotive).
    #[arg(long)]
    pub preset: Option<String>,
    /// DBC used to encode the CAN log (default: dbc/reference_vehicle.dbc of the working
    /// directory, else of the source tree canav was built from).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
}

fn default_dbc() -> PathBuf {
    let local = PathBuf::from("dbc/reference_vehicle.dbc");
    if local.exists() {
        return local;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dbc/reference_vehicle.dbc")
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dbc = args.dbc.clone().unwrap_or_else(default_dbc);
    let scn = Scenario::from_file(&args.scenario)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let sim = simulate(&scn, args.preset.as_deref(), args.seed)?;
    output::write_text_outputs(&sim, &args.out)?;
    let frames = output::write_can(&sim, &dbc, &args.out.join("can.candump.log"))
        .with_context(|| format!("encoding CAN through {}", dbc.display()))?;
    let end = sim.truth.last().map(|s| s.t).unwrap_or(0.0);
    let dist = sim.truth.last().map(|s| s.dist_m).unwrap_or(0.0);
    println!(
        "simulated `{}` (seed {}, preset {}): {:.0} s, {:.2} km, {} CAN frames, {} GNSS epochs, {} outages -> {}",
        sim.scenario.name,
        sim.scenario.seed,
        sim.sensors.preset,
        end,
        dist / 1000.0,
        frames,
        sim.gnss.len(),
        sim.scenario.outages.len(),
        args.out.display()
    );
    Ok(())
}
