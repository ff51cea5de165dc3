//! Subcommands of the `canav` binary (anyhow lives here, not in the library).

pub mod dbc;
pub mod eval;
pub mod fos;
pub mod nmea;
pub mod replay;
pub mod replay_batch;
pub mod run;
pub mod sim;
