#![no_main]
//! Fuzz target `state`: see `harness::state`.

#[path = "harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::state(data));
