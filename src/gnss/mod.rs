//! GNSS input: NMEA 0183 sentences turned into [`GnssFix`]es, and NMEA logs read in epoch order.
//!
//! Owns the fix type every consumer (navigator, metrics, CLI) shares. Pure parsing: no serial
//! I/O here (the live serial source lives in `service`).

mod fix;

pub use fix::{FixMode, GnssFix};
