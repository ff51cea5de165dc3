//! `canav fos fit`: Fast Orthogonal Search system identification on columns of a CSV file.

use std::ops::Range;
use std::path::PathBuf;

use anyhow::{bail, Context};
use canav::nav::fos::{fos_search, mse_percent, CandidateSpec, FosOptions};
use serde_json::json;

/// Arguments of `canav fos`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Identify a NARX model y(n) = Σ a_m p_m(n) by Fast Orthogonal Search.
    ///
    /// Candidates: the constant `1`, x(n-l) for l = min-delay-in..max-delay-in of every input,
    /// y(n-k) for k = 1..max-delay-out, and all their products up to max-order (squares written
    /// `x(n-1)^2`). One input is named `x`, several `x1`, `x2`, … in the order given. Prints the
    /// selected terms in order of selection with coefficient, MSE reduction Q and the MSE after
    /// each term (also as % of the output variance); `--json` prints
    /// {"terms":[{"term":"x(n-1)","coef":0.18,"q":..,"mse":..},...],"mse":..,"mse_percent":..,...}.
    Fit(FitArgs),
}

#[derive(clap::Args)]
struct FitArgs {
    /// CSV file with a header row.
    #[arg(long)]
    data: PathBuf,
    /// Column of the output y.
    #[arg(long)]
    output: String,
    /// Column of an input (repeat for several inputs).
    #[arg(long = "input")]
    inputs: Vec<String>,
    /// Smallest input delay (0 lets x(n) enter the model).
    #[arg(long, default_value_t = 1)]
    min_delay_in: usize,
    /// Largest input delay l.
    #[arg(long)]
    max_delay_in: usize,
    /// Largest output delay k (0: no output terms, an NFIR model).
    #[arg(long)]
    max_delay_out: usize,
    /// Largest product order of the candidates.
    #[arg(long, default_value_t = 2)]
    max_order: usize,
    /// Largest number of terms, the constant included (stopping rule 1).
    #[arg(long, default_value_t = 10)]
    max_terms: usize,
    /// Data rows to fit, A..B (0-based, B exclusive, header not counted); default all.
    #[arg(long, value_parser = parse_rows)]
    fit_rows: Option<Range<usize>>,
    /// Rows for a held-out one-step prediction test, C..D.
    #[arg(long, value_parser = parse_rows)]
    test_rows: Option<Range<usize>>,
    /// Stop when MSE / mean(y²) falls below this (stopping rule 2).
    #[arg(long, default_value_t = 1e-12)]
    threshold: f64,
    /// Stop when the best term reduces the MSE by less than FACTOR/N · MSE, i.e. no more than a
    /// white-noise candidate would (stopping rule 3); 0 disables the rule.
    #[arg(long, default_value_t = 4.0)]
    noise_factor: f64,
    /// Let the constant compete like any term instead of selecting it first.
    #[arg(long)]
    no_constant_first: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn parse_rows(s: &str) -> Result<Range<usize>, String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected A..B, got {s:?}"))?;
    let a: usize = a
        .trim()
        .parse()
        .map_err(|_| format!("bad row number {a:?}"))?;
    let b: usize = b
        .trim()
        .parse()
        .map_err(|_| format!("bad row number {b:?}"))?;
    if b <= a {
        return Err(format!("empty row range {s}"));
    }
    Ok(a..b)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Fit(a) => fit(a),
    }
}

/// Reads the named columns as f64 (every row must have a number in each).
fn read_columns(path: &PathBuf, names: &[&str]) -> anyhow::Result<Vec<Vec<f64>>> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("opening {}", path.display()))?;
    let header = rdr.headers().context("reading the CSV header")?.clone();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| {
            header.iter().position(|h| h == *n).with_context(|| {
                format!(
                    "no column {n:?} in {} (columns: {})",
                    path.display(),
                    header.iter().collect::<Vec<_>>().join(", ")
                )
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let mut cols = vec![Vec::new(); names.len()];
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.with_context(|| format!("reading data row {row}"))?;
        for (c, &i) in idx.iter().enumerate() {
            let cell = rec.get(i).unwrap_or("");
            let v: f64 = cell.parse().with_context(|| {
                format!(
                    "data row {row}, column {:?}: not a number: {cell:?}",
                    names[c]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "data row {row}, column {:?}: {cell} is not finite",
                    names[c]
                );
            }
            cols[c].push(v);
        }
    }
    Ok(cols)
}

fn fit(a: FitArgs) -> anyhow::Result<()> {
    if a.inputs.is_empty() && a.max_delay_out == 0 {
        bail!("no candidates: give --input columns or --max-delay-out > 0");
    }
    if a.min_delay_in > a.max_delay_in {
        bail!(
            "--min-delay-in {} exceeds --max-delay-in {}",
            a.min_delay_in,
            a.max_delay_in
        );
    }
    if a.max_order == 0 {
        bail!("--max-order must be at least 1");
    }
    let mut names: Vec<&str> = a.inputs.iter().map(String::as_str).collect();
    names.push(&a.output);
    let cols = read_columns(&a.data, &names)?;
    let (y, xs) = cols.split_last().context("no columns")?;
    let inputs: Vec<&[f64]> = xs.iter().map(Vec::as_slice).collect();
    let len = y.len();
    let fit_rows = a.fit_rows.clone().unwrap_or(0..len);
    if fit_rows.end > len {
        bail!(
            "--fit-rows {}..{} beyond the {len} data rows",
            fit_rows.start,
            fit_rows.end
        );
    }
    let spec = CandidateSpec {
        n_inputs: inputs.len(),
        min_lag_in: a.min_delay_in,
        max_lag_in: a.max_delay_in,
        max_lag_out: a.max_delay_out,
        max_order: a.max_order,
        constant: true,
        sinusoids_rad_per_sample: Vec::new(),
        time_term: false,
    };
    let cands = spec.terms();
    let opts = FosOptions {
        max_terms: a.max_terms,
        mse_ratio_threshold: (a.threshold > 0.0).then_some(a.threshold),
        noise_factor: (a.noise_factor > 0.0).then_some(a.noise_factor),
        force_constant: !a.no_constant_first,
        ..FosOptions::default()
    };
    let fit = fos_search(&cands, &inputs, y, fit_rows.clone(), &opts)?;
    let n0 = spec.max_lag();
    let record = &y[fit_rows.start + n0..fit_rows.end];
    let pct = |mse: f64| mse_percent(mse, record);
    let test = match a.test_rows.clone() {
        Some(r) if r.end > len => bail!(
            "--test-rows {}..{} beyond the {len} data rows",
            r.start,
            r.end
        ),
        Some(r) if r.start + n0 >= r.end => bail!(
            "--test-rows {}..{} shorter than the largest delay {n0}",
            r.start,
            r.end
        ),
        Some(r) => {
            let mse = fit.model.one_step_mse(&inputs, y, r.clone(), n0);
            Some((r.clone(), mse, mse_percent(mse, &y[r.start + n0..r.end])))
        }
        None => None,
    };
    let terms = fit.model.term_strings();
    let input_names: serde_json::Map<String, serde_json::Value> = a
        .inputs
        .iter()
        .enumerate()
        .map(|(i, n)| {
            (
                if inputs.len() == 1 {
                    "x".to_string()
                } else {
                    format!("x{}", i + 1)
                },
                json!(n),
            )
        })
        .collect();

    if a.json {
        let mut out = json!({
            "terms": terms.iter().zip(&fit.model.coefs).zip(&fit.steps).map(|((t, c), s)| json!({
                "term": t, "coef": c, "q": s.q, "mse": s.mse.max(0.0),
            })).collect::<Vec<_>>(),
            "mse": fit.mse(),
            "mse_percent": pct(fit.mse()),
            "n_candidates": cands.len(),
            "n_record": fit.n_record,
            "fit_rows": [fit_rows.start, fit_rows.end],
            "stop": fit.stop,
            "inputs": input_names,
            "output": a.output,
        });
        if let Some((r, mse, p)) = test {
            out["test"] = json!({"rows": [r.start, r.end], "mse": mse, "mse_percent": p});
        }
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    let names: Vec<String> = input_names
        .iter()
        .map(|(k, v)| format!("{k} = {}", v.as_str().unwrap_or("")))
        .collect();
    println!(
        "FOS: y = {}{}{}; {} candidates, record rows {}..{} ({} samples), stopped: {}",
        a.output,
        if names.is_empty() { "" } else { ", " },
        names.join(", "),
        cands.len(),
        fit_rows.start + n0,
        fit_rows.end,
        fit.n_record,
        serde_json::to_value(fit.stop)?.as_str().unwrap_or("?"),
    );
    let width = terms.iter().map(String::len).max().unwrap_or(4).max(4);
    println!(
        "{:>3}  {:<width$}  {:>14}  {:>12}  {:>12}  {:>9}",
        "#", "term", "coef", "Q", "MSE", "MSE %"
    );
    for (i, ((t, c), s)) in terms
        .iter()
        .zip(&fit.model.coefs)
        .zip(&fit.steps)
        .enumerate()
    {
        let mse = s.mse.max(0.0);
        println!(
            "{i:>3}  {t:<width$}  {c:>14.7}  {:>12.5e}  {mse:>12.5e}  {:>9.5}",
            s.q,
            pct(mse)
        );
    }
    if let Some((r, mse, p)) = test {
        println!(
            "test rows {}..{}: one-step MSE {mse:.5e} ({p:.5} %)",
            r.start, r.end
        );
    }
    Ok(())
}
