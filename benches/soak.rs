//! Soak run (issue 11 item 9): `cargo bench --bench soak -- HOURS` (default 24) drives
//! `canav::sim::soak` for HOURS simulated hours at full speed in this process alone and prints,
//! per simulated hour, the process's VmRSS with the covariance and solution checks' results.
//! `bench/soak/run.sh` runs it and keeps the table.

fn vm_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() {
    let hours: u32 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(24);
    let started = std::time::Instant::now();
    println!("hour  events     solutions  max_h_std_m  min_eig    max_eig    restarts  VmRSS_MiB  wall_s");
    let mut rss = Vec::new();
    let result = canav::sim::soak::run(hours, canav::nav::SystemKind::RissGnss, |r| {
        let kib = vm_rss_kib().unwrap_or(0);
        rss.push(kib);
        println!(
            "{:>4}  {:>9}  {:>9}  {:>11.2}  {:>9.2e}  {:>9.2e}  {:>8}  {:>9.1}  {:>6.0}",
            r.hour,
            r.events,
            r.solutions,
            r.max_h_std_m,
            r.min_eig,
            r.max_eig,
            r.time_restarts,
            kib as f64 / 1024.0,
            started.elapsed().as_secs_f64()
        );
    });
    match result {
        Ok(_) => {
            if let (Some(first), Some(last)) = (rss.first(), rss.last()) {
                println!(
                    "RSS at 1 h: {:.1} MiB, at {hours} h: {:.1} MiB (growth {:+.1} MiB)",
                    *first as f64 / 1024.0,
                    *last as f64 / 1024.0,
                    (*last as f64 - *first as f64) / 1024.0
                );
            }
        }
        Err(e) => {
            eprintln!("soak failed: {e}");
            std::process::exit(1);
        }
    }
}
