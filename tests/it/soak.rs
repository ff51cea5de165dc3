//! The short soak in `cargo test` (issue 11 item 9; `bench/soak/run.sh` runs 24 h): two
//! simulated hours, each with a 60 s GNSS outage, through the navigator. The covariance stays
//! finite, symmetric and positive definite at every simulated minute, the navigator never
//! restarts across the hour boundary, and the second hour's solutions and uncertainty match the
//! first's (no drift of the filter's own state).

#[test]
fn two_simulated_hours_keep_the_covariance_positive_definite() {
    let reports = canav::sim::soak::run(2, canav::nav::SystemKind::RissGnss, |r| {
        eprintln!("{r:?}");
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(reports.len(), 2);
    for r in &reports {
        assert_eq!(r.time_restarts, 0);
        // 10 Hz solutions over the hour (the first hour loses the initialization).
        assert!(r.solutions > 35_900, "{r:?}");
        assert!(r.min_eig > 0.0 && r.max_eig.is_finite(), "{r:?}");
        // σ grows in the 60 s outage but stays metre-level.
        assert!(r.max_h_std_m < 10.0, "{r:?}"); // measured 6.3 m at the end of the outage
    }
    let (a, b) = (&reports[0], &reports[1]);
    assert!(
        (b.max_h_std_m / a.max_h_std_m - 1.0).abs() < 0.5,
        "{a:?} vs {b:?}"
    );
}
