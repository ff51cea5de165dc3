//! `canav replay --drives ...`: many drives, one replay per worker thread, and one summary
//! table across them (stdout and `<out>/drives.csv`).
//!
//! A drive is a directory holding its candump logs (`*.candump.log` or `*.log`, merged by
//! timestamp, as repeated `--can`) and at most one NMEA log (`*.nmea`). A `--drives` argument is
//! such a directory, a directory of drive directories, or a text file listing drive directories
//! one per line (`#` comments; relative paths are relative to the list file). Each drive's
//! outputs go to `<out>/<drive name>/`, as a single replay writes them; a drive that fails is a
//! row with its error, never the end of the batch.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use canav::replay::{ReplayInput, ReplayOutput};

/// One drive found on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// Output subdirectory name: the drive directory's name, made unique.
    pub name: String,
    pub can_logs: Vec<PathBuf>,
    pub nmea: Option<PathBuf>,
}

fn is_can_log(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.ends_with(".log"))
}

fn is_nmea(p: &Path) -> bool {
    p.extension().is_some_and(|e| e == "nmea")
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// The drive in `dir`, if it holds at least one CAN log.
fn drive_in(dir: &Path) -> Result<Option<Drive>> {
    let files: Vec<PathBuf> = sorted_entries(dir)?
        .into_iter()
        .filter(|p| p.is_file())
        .collect();
    let can_logs: Vec<PathBuf> = files.iter().filter(|p| is_can_log(p)).cloned().collect();
    if can_logs.is_empty() {
        return Ok(None);
    }
    let nmea: Vec<&PathBuf> = files.iter().filter(|p| is_nmea(p)).collect();
    if nmea.len() > 1 {
        bail!(
            "{}: {} NMEA logs ({}); a drive has at most one",
            dir.display(),
            nmea.len(),
            nmea.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".into());
    Ok(Some(Drive {
        name,
        can_logs,
        nmea: nmea.first().map(|p| (*p).clone()),
    }))
}

/// Expands `--drives` arguments into drives, in argument order, then sorted by path within
/// a directory of drives. Names are made unique (`name`, `name-2`, ...).
pub fn find_drives(args: &[PathBuf]) -> Result<Vec<Drive>> {
    let mut drives = Vec::new();
    for a in args {
        if a.is_file() {
            let text =
                std::fs::read_to_string(a).with_context(|| format!("reading {}", a.display()))?;
            let base = a.parent().unwrap_or(Path::new("."));
            for (k, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let dir = base.join(line);
                match drive_in(&dir)? {
                    Some(d) => drives.push(d),
                    None => bail!(
                        "{} line {}: {} holds no candump log (*.log)",
                        a.display(),
                        k + 1,
                        dir.display()
                    ),
                }
            }
        } else if a.is_dir() {
            if let Some(d) = drive_in(a)? {
                drives.push(d);
                continue;
            }
            let mut found = false;
            for sub in sorted_entries(a)?.into_iter().filter(|p| p.is_dir()) {
                if let Some(d) = drive_in(&sub)? {
                    drives.push(d);
                    found = true;
                }
            }
            if !found {
                bail!(
                    "{}: neither a drive (no *.log candump file) nor a directory of drives",
                    a.display()
                );
            }
        } else {
            bail!("--drives {}: no such file or directory", a.display());
        }
    }
    let mut seen = std::collections::HashMap::<String, usize>::new();
    for d in &mut drives {
        let n = seen.entry(d.name.clone()).or_insert(0);
        *n += 1;
        if *n > 1 {
            d.name = format!("{}-{}", d.name, n);
        }
    }
    Ok(drives)
}

/// One row of the summary table.
#[derive(Debug, Clone)]
pub struct DriveRow {
    pub name: String,
    pub result: Result<DriveFigures, String>,
}

#[derive(Debug, Clone, Default)]
pub struct DriveFigures {
    pub frames: u64,
    pub span_s: f64,
    pub gnss_used: u64,
    pub solutions: u64,
    pub gnss_rejected: u64,
    pub clock_offset_ms: f64,
    pub run_time_s: f64,
}

impl DriveFigures {
    fn of(r: &ReplayOutput, run_time_s: f64) -> Self {
        let s = &r.summary;
        Self {
            frames: s.can_logs.iter().map(|l| l.frames as u64).sum(),
            span_s: s.span_s,
            gnss_used: s.gnss.fixes_used,
            solutions: s.solutions,
            gnss_rejected: s.navigator.gnss.rejected_gate + s.navigator.gnss.rejected_invalid,
            clock_offset_ms: s.calibration.clock_offset.offset_s * 1e3,
            run_time_s,
        }
    }
    fn x_real_time(&self) -> f64 {
        if self.run_time_s > 0.0 {
            self.span_s / self.run_time_s
        } else {
            0.0
        }
    }
}

/// Replays every drive with `jobs` worker threads (each takes the next drive when it is done);
/// `make_input` builds a drive's input from the shared settings. Rows come back in drive order.
pub fn run_batch(
    drives: &[Drive],
    jobs: usize,
    out: &Path,
    make_input: &(dyn Fn(&Drive) -> Result<ReplayInput> + Sync),
) -> Vec<DriveRow> {
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<Option<DriveRow>>> = Mutex::new(vec![None; drives.len()]);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, drives.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(d) = drives.get(i) else { break };
                let started = Instant::now();
                let result = make_input(d)
                    .and_then(|input| super::replay::replay_quiet(&input, &out.join(&d.name)))
                    .map_err(|e| format!("{e:#}"))
                    .and_then(|r| {
                        // A log that stopped on a read error is a failed drive, not a short one.
                        match r.summary.can_logs.iter().find_map(|l| {
                            l.io_error
                                .as_ref()
                                .map(|e| format!("reading {}: {e}", l.path))
                        }) {
                            Some(e) => Err(e),
                            None => Ok(DriveFigures::of(&r, started.elapsed().as_secs_f64())),
                        }
                    });
                let row = DriveRow {
                    name: d.name.clone(),
                    result,
                };
                if let Ok(mut rows) = rows.lock() {
                    rows[i] = Some(row);
                }
            });
        }
    });
    rows.into_inner()
        .unwrap_or_default()
        .into_iter()
        .zip(drives)
        .map(|(r, d)| {
            r.unwrap_or_else(|| DriveRow {
                name: d.name.clone(),
                result: Err("worker thread panicked".into()),
            })
        })
        .collect()
}

/// The summary table (text, for stdout) and the same rows as CSV.
pub fn format_rows(rows: &[DriveRow], wall_s: f64, jobs: usize) -> (String, String) {
    let mut table = format!(
        "{:<24} {:>9} {:>8} {:>6} {:>7} {:>7} {:>9} {:>7} {:>9}  status\n",
        "drive", "frames", "span s", "fixes", "rej", "sols", "clock ms", "run s", "x real"
    );
    let mut csv = String::from(
        "drive,frames,span_s,gnss_used,gnss_rejected,solutions,clock_offset_ms,run_s,x_real_time,status\n",
    );
    let mut total = DriveFigures::default();
    let mut failed = 0;
    for r in rows {
        match &r.result {
            Ok(f) => {
                table.push_str(&format!(
                    "{:<24} {:>9} {:>8.1} {:>6} {:>7} {:>7} {:>+9.1} {:>7.2} {:>9.0}  ok\n",
                    r.name,
                    f.frames,
                    f.span_s,
                    f.gnss_used,
                    f.gnss_rejected,
                    f.solutions,
                    f.clock_offset_ms,
                    f.run_time_s,
                    f.x_real_time()
                ));
                csv.push_str(&format!(
                    "{},{},{:.3},{},{},{},{:.1},{:.3},{:.0},ok\n",
                    csv_field(&r.name),
                    f.frames,
                    f.span_s,
                    f.gnss_used,
                    f.gnss_rejected,
                    f.solutions,
                    f.clock_offset_ms,
                    f.run_time_s,
                    f.x_real_time()
                ));
                total.frames += f.frames;
                total.span_s += f.span_s;
                total.gnss_used += f.gnss_used;
                total.gnss_rejected += f.gnss_rejected;
                total.solutions += f.solutions;
                total.run_time_s += f.run_time_s;
            }
            Err(e) => {
                failed += 1;
                table.push_str(&format!("{:<24} {:>80}  FAILED: {e}\n", r.name, ""));
                csv.push_str(&format!(
                    "{},,,,,,,,,{}\n",
                    csv_field(&r.name),
                    csv_field(&format!("FAILED: {e}"))
                ));
            }
        }
    }
    let x_wall = if wall_s > 0.0 {
        total.span_s / wall_s
    } else {
        0.0
    };
    table.push_str(&format!(
        "{:<24} {:>9} {:>8.1} {:>6} {:>7} {:>7} {:>9} {:>7.2} {:>9.0}  {} ok, {failed} failed; {:.2} s wall on {jobs} threads ({x_wall:.0}x real time)\n",
        "total",
        total.frames,
        total.span_s,
        total.gnss_used,
        total.gnss_rejected,
        total.solutions,
        "",
        total.run_time_s,
        total.x_real_time(),
        rows.len() - failed,
        wall_s,
    ));
    (table, csv)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, "").unwrap();
    }

    #[test]
    fn finds_drives_in_a_directory_of_drives_a_drive_and_a_list() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        touch(&root.join("fleet/b/can1.log"));
        touch(&root.join("fleet/b/can0.candump.log"));
        touch(&root.join("fleet/b/gps.nmea"));
        touch(&root.join("fleet/a/x.candump.log"));
        touch(&root.join("fleet/notes/readme.txt"));
        touch(&root.join("other/a/y.log"));
        std::fs::write(root.join("list.txt"), "# fleet\nother/a\n\n").unwrap();
        let drives = find_drives(&[
            root.join("fleet"),
            root.join("fleet/b"),
            root.join("list.txt"),
        ])
        .unwrap();
        let names: Vec<&str> = drives.iter().map(|d| d.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "b-2", "a-2"]);
        assert_eq!(drives[0].nmea, None);
        assert_eq!(
            drives[1].can_logs,
            [
                root.join("fleet/b/can0.candump.log"),
                root.join("fleet/b/can1.log")
            ]
        );
        assert_eq!(drives[1].nmea, Some(root.join("fleet/b/gps.nmea")));
        assert_eq!(drives[3].can_logs, [root.join("other/a/y.log")]);
    }

    #[test]
    fn refuses_what_is_not_a_drive() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        touch(&root.join("empty/readme.txt"));
        touch(&root.join("two/a.log"));
        touch(&root.join("two/a.nmea"));
        touch(&root.join("two/b.nmea"));
        std::fs::write(root.join("list.txt"), "empty\n").unwrap();
        let err = |p: &str| format!("{:#}", find_drives(&[root.join(p)]).unwrap_err());
        assert!(err("empty").contains("neither a drive"), "{}", err("empty"));
        assert!(err("two").contains("2 NMEA logs"), "{}", err("two"));
        assert!(
            err("missing").contains("no such file"),
            "{}",
            err("missing")
        );
        assert!(err("list.txt").contains("line 1"), "{}", err("list.txt"));
    }

    #[test]
    fn table_totals_and_failures() {
        let ok = |name: &str, span: f64, run: f64| DriveRow {
            name: name.into(),
            result: Ok(DriveFigures {
                frames: 1000,
                span_s: span,
                solutions: 10,
                run_time_s: run,
                ..Default::default()
            }),
        };
        let rows = vec![
            ok("a", 60.0, 0.5),
            DriveRow {
                name: "b,c".into(),
                result: Err("cannot read CAN log".into()),
            },
            ok("d", 120.0, 0.5),
        ];
        let (table, csv) = format_rows(&rows, 0.6, 2);
        let total = table.lines().last().unwrap();
        assert!(total.starts_with("total"), "{table}");
        // 180 s of drives in 1 s of replay time, 0.6 s wall.
        assert!(total.contains(" 180 "), "{total}");
        assert!(total.contains("2 ok, 1 failed"), "{total}");
        assert!(total.contains("(300x real time)"), "{total}");
        assert!(table.contains("FAILED: cannot read CAN log"), "{table}");
        assert_eq!(csv.lines().count(), 4);
        assert!(
            csv.contains("\"b,c\",,,,,,,,,FAILED: cannot read CAN log"),
            "{csv}"
        );
        assert!(
            csv.contains("d,1000,120.000,0,0,10,0.0,0.500,240,ok"),
            "{csv}"
        );
    }
}
