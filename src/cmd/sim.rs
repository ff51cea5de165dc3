//! `canav sim`: run a scenario and write the simulated drive.

use std::path::PathBuf;

use anyhow::Context;
use canav::sim::{car_conventions, output, scenario::Scenario, simulate};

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
    /// Override the sensor preset (xbow, vti, automotive, real-car).
    #[arg(long)]
    pub preset: Option<String>,
    /// DBC used to encode the CAN log (default: dbc/reference_vehicle.dbc of the working
    /// directory, else of the source tree canav was built from).
    #[arg(long, conflicts_with = "car")]
    pub dbc: Option<PathBuf>,
    /// Encode the CAN log as a real car's frames (its opendbc DBCs, signs from the simulator's
    /// fixed convention table): `toyota_rav4_2017`.
    #[arg(long)]
    pub car: Option<String>,
}

/// The repository root holding `dbc/`: the working directory, else the source tree canav was
/// built from.
fn dbc_root() -> PathBuf {
    if PathBuf::from("dbc/reference_vehicle.dbc").exists() {
        return PathBuf::from(".");
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn default_dbc() -> PathBuf {
    dbc_root().join("dbc/reference_vehicle.dbc")
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let car = match args.car.as_deref() {
        None => None,
        Some(name) => Some(car_conventions::car(name).ok_or_else(|| {
            let known: Vec<&str> = car_conventions::CARS.iter().map(|c| c.name).collect();
            anyhow::anyhow!("unknown car `{name}` (known: {})", known.join(", "))
        })?),
    };
    let dbc = args.dbc.clone().unwrap_or_else(default_dbc);
    let scn = Scenario::from_file(&args.scenario)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let sim = simulate(&scn, args.preset.as_deref(), args.seed)?;
    output::write_text_outputs(&sim, &args.out)?;
    let can_path = args.out.join("can.candump.log");
    let frames = match car {
        Some(c) => output::write_can_car(&sim, c, &dbc_root(), &can_path)
            .with_context(|| format!("encoding CAN as {}", c.name))?,
        None => output::write_can(&sim, &dbc, &can_path)
            .with_context(|| format!("encoding CAN through {}", dbc.display()))?,
    };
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
