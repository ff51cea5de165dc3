#![no_main]
//! Fuzz target `dbc`: see `harness::dbc`.

#[path = "harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::dbc(data));
