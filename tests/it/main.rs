//! canav's integration tests, one binary (linking ~30 separate test crates cost minutes of
//! every cold `cargo test`). Each module is one former `tests/<name>.rs`; run one with
//! `cargo test --test it <module>::`. `tests/vcan.rs` stays its own binary: it runs inside the
//! qemu guest of `tests/vm/run-vcan-tests.sh`.

mod common;
#[path = "../vm/support.rs"]
mod support;

mod candump_roundtrip;
mod clients;
mod clients_rav4;
mod dbc_cantools;
mod dbc_cli;
mod dbc_codec;
mod dbc_fixtures;
mod dbc_honda_real;
mod dbc_parse_fuzz;
mod dbc_roundtrip;
mod eval_cli;
mod eval_end_to_end;
mod exit_codes;
mod fault_injection;
mod fos_cli;
mod fos_sysidentpy;
mod fuzz_regressions;
mod gnss_recovery;
mod gnss_time_faults;
mod junk_lines;
mod mag_pipeline;
mod nav_drives;
mod nav_init;
mod nmea_cli;
mod nmea_epoch;
mod nmea_fuzz;
mod nmea_gpsd;
mod readme_help;
mod real_radar;
mod real_rav4;
mod replay_cli;
mod replay_rav4;
mod run_without_can;
mod service_metrics;
mod service_tx_counts;
mod sim_can;
mod sim_nmea;
mod sim_radar_world;
mod sim_real_car;
mod sim_sample;
mod sim_trajectory;
mod sim_truth;
mod skip_report;
mod soak;
mod state_in;
mod time_faults;
mod tx_safety;
mod vehicle_profiles;
