#![no_main]
//! Fuzz target `candump`: see `harness::candump`.

#[path = "harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::candump(data));
