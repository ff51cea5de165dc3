//! canav — a navigation gateway for road vehicles.
//!
//! The crate turns a vehicle's own CAN buses (decoded through its DBC files) and an NMEA GNSS
//! receiver into a continuous position solution that survives GNSS outages, following the
//! 3D-RISS / EKF / magnetometer / radar / FOS pipeline of the thesis in `shared/seed/thesis.txt`.
//!
//! Module map (each module's own `//!` says what it owns):
//! - [`bounded_line`]: line reading with a length bound, for every text log canav reads.
//! - [`bus`]: CAN frames, candump `-L` reader/writer.
//! - [`canout`]: solutions -> canav.dbc frames (live CAN output and `replay --can-out`).
//! - [`dbc`]: DBC loading and compiled decode/encode plans.
//! - [`gnss`]: NMEA 0183 parsing into [`gnss::GnssFix`], NMEA log reading.
//! - [`vehicle`]: vehicle profiles that map DBC signals to navigation measurements.
//! - [`config`]: service configuration (`canav.toml`).
//! - [`nav`]: the pure navigation core (no I/O, no clock, no async).
//! - [`replay`]: offline replay of candump + NMEA logs, outage masks, solution outputs.
//! - [`sim`]: trajectory and sensor simulator, evaluation metrics.
//! - [`service`]: the live gateway (tokio tasks, SocketCAN, serial, log inputs, metrics).
//! - [`output`]: client outputs on the solution stream (gpsd protocol, NMEA, MQTT, CAN log).
//! - [`text`]: allocation-free number and line formatting for the text outputs.
//!
//! No `unsafe` code (denied crate-wide; the tests' libc calls for ptys and signals are test
//! code only) but one call: `nav::wide` runs the filter's inner loops compiled for AVX2 after
//! checking that the CPU has it.

#![deny(unsafe_code)]

pub mod aligned_reader;
pub mod bounded_line;
pub mod bus;
pub mod canout;
pub mod config;
pub mod dbc;
pub mod gnss;
pub mod nav;
pub mod output;
pub mod replay;
pub mod service;
pub mod sim;
pub mod text;
pub mod vehicle;
