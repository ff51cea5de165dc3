#![no_main]
//! Fuzz target `nmea`: see `harness::nmea`.

#[path = "harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::nmea(data));
