//! `canav eval`: per-outage metrics of one or more solutions against truth.

use std::path::PathBuf;

use anyhow::Context;
use canav::sim::eval::{evaluate, format_table, system_label, Outage};
use canav::sim::output::{parse_outage, read_outages};
use canav::sim::truth::read_nav_csv;

/// Arguments of `canav eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Solution CSV (repeatable); labelled by its `system` column or file name.
    #[arg(long, required = true)]
    pub solution: Vec<PathBuf>,
    /// Truth CSV.
    #[arg(long)]
    pub truth: PathBuf,
    /// Outage START_UNIX:SECONDS (repeatable). Default: `outages.txt` next to the truth file.
    #[arg(long)]
    pub outage: Vec<String>,
    /// Read the outages from this file (START_UNIX:SECONDS per line).
    #[arg(long)]
    pub outages_file: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write track.png and error.png into this directory.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let truth = read_nav_csv(&args.truth)?;
    let mut outs: Vec<(f64, f64)> = args
        .outage
        .iter()
        .map(|s| parse_outage(s))
        .collect::<Result<_, _>>()?;
    if let Some(f) = &args.outages_file {
        outs.extend(read_outages(f)?);
    } else if args.outage.is_empty() {
        let f = args.truth.with_file_name("outages.txt");
        if f.exists() {
            outs.extend(read_outages(&f)?);
        }
    }
    let outages: Vec<Outage> = outs
        .iter()
        .map(|&(s, d)| Outage {
            start_unix: s,
            duration_s: d,
        })
        .collect();
    let mut reports = Vec::new();
    let mut sols = Vec::new();
    for p in &args.solution {
        let rows = read_nav_csv(p)?;
        let stem = p
            .parent()
            .and_then(|d| d.file_name())
            .map(|d| {
                format!(
                    "{}/{}",
                    d.to_string_lossy(),
                    p.file_stem().unwrap_or_default().to_string_lossy()
                )
            })
            .unwrap_or_else(|| p.display().to_string());
        let mut label = system_label(&rows, &stem);
        if reports
            .iter()
            .any(|r: &canav::sim::eval::Report| r.system == label)
        {
            label = format!("{label} ({stem})");
        }
        reports.push(
            evaluate(&label, &rows, &truth, &outages)
                .with_context(|| format!("evaluating {}", p.display()))?,
        );
        sols.push((label, rows));
    }
    if let Some(dir) = &args.plot {
        let files = canav::sim::plot::plot_all(dir, &truth, &sols, &reports, &outages)?;
        if !args.json {
            for f in files {
                eprintln!("wrote {}", f.display());
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    } else {
        print!("{}", format_table(&reports));
    }
    Ok(())
}
