//! Transmit safety (issue 11 item 7): what canav refuses before it puts a frame on a bus, and
//! the hard rate ceiling while it runs.
//!
//! At start-up (`canav run` and `--check`, before any socket is opened), [`check`] refuses:
//! - two transmitted messages on one id (`[output.ids]` overrides, or a DBC that repeats one);
//! - a transmitted id that any input DBC defines: on the car's bus a receiver could not tell
//!   canav's frame from the ECU's (`CANAV_Time = 0x0AA` is the RAV4's WHEEL_SPEEDS). Every input
//!   DBC counts, not only the bus named like the output interface, because interface names say
//!   nothing about which physical bus a port is wired to;
//! - an `[output] dbc` whose transmitted messages differ from `dbc/canav.dbc` (the bundled copy
//!   compiled into canav) in size or in any signal's layout or scaling: receivers decode with
//!   canav.dbc, so another layout would be garbage to them. Ids may differ (use `[output.ids]`).
//!
//! An output interface that is also an input is refused by [`crate::config::ServiceConfig`]
//! itself. [`RateLimit`] is the running ceiling (`[output] max_frames_per_s`).

use std::collections::BTreeMap;

use crate::canout::CanOutput;
use crate::dbc::Dbc;

/// The canav.dbc this binary was built with: the one layout receivers are given.
const CANAV_DBC: &str = include_str!("../../dbc/canav.dbc");

/// A named DBC whose message ids the output must not use.
pub struct InputDbc<'a> {
    pub bus: &'a str,
    pub path: String,
    pub dbc: &'a Dbc,
}

/// Refuses an output set-up that could spoof or garble frames on the bus; see the module
/// documentation. `output_dbc` is the loaded `[output] dbc`.
pub fn check(canout: &CanOutput, output_dbc: &Dbc, inputs: &[InputDbc<'_>]) -> Result<(), String> {
    check_layout(output_dbc)?;
    let mut by_id: BTreeMap<(u32, bool), &str> = BTreeMap::new();
    for (name, id, ext) in canout.message_ids() {
        if let Some(other) = by_id.insert((id, ext), name) {
            return Err(format!(
                "output messages {other} and {name} are both on id {id:#X}: give each its own id in [output.ids]"
            ));
        }
        for input in inputs {
            if let Some(m) = input.dbc.message_by_id(id, ext) {
                return Err(format!(
                    "output message {name} on id {id:#X} collides with {} of input bus {} ({}): canav's frame would spoof it; choose another id in [output.ids]",
                    m.name(),
                    input.bus,
                    input.path
                ));
            }
        }
    }
    Ok(())
}

/// The transmitted messages of `dbc` must have canav.dbc's size and signal layout.
pub fn check_layout(dbc: &Dbc) -> Result<(), String> {
    let reference = Dbc::parse(CANAV_DBC).map_err(|e| format!("bundled canav.dbc: {e}"))?;
    for want in reference.messages() {
        let Some(got) = dbc.message_by_name(want.name()) else {
            return Err(format!(
                "[output] dbc has no message {}: only dbc/canav.dbc's messages can be transmitted",
                want.name()
            ));
        };
        if got.size() != want.size() {
            return Err(format!(
                "[output] dbc message {} is {} bytes, canav.dbc's is {}: only canav.dbc's layout is supported (ids may change through [output.ids])",
                want.name(),
                got.size(),
                want.size()
            ));
        }
        for w in want.signals() {
            let Some(g) = got.signal(w.name()) else {
                return Err(format!(
                    "[output] dbc message {} has no signal {}",
                    want.name(),
                    w.name()
                ));
            };
            let layout = |s: &crate::dbc::Signal| {
                (
                    s.start_bit(),
                    s.size(),
                    s.byte_order(),
                    s.is_signed(),
                    s.factor().to_bits(),
                    s.offset().to_bits(),
                    s.mux(),
                )
            };
            if layout(g) != layout(w) {
                return Err(format!(
                    "[output] dbc signal {}.{} differs from canav.dbc's (start bit, size, byte order, sign, factor, offset or multiplexing): only canav.dbc's layout is supported",
                    want.name(),
                    w.name()
                ));
            }
        }
    }
    Ok(())
}

/// Token bucket over all transmitted frames: at most `rate` frames per second on average and
/// `rate` in any burst (one second's worth).
#[derive(Debug, Clone)]
pub struct RateLimit {
    rate: f64,
    tokens: f64,
    last_s: Option<f64>,
}

impl RateLimit {
    pub fn new(frames_per_s: f64) -> Self {
        Self {
            rate: frames_per_s,
            tokens: frames_per_s,
            last_s: None,
        }
    }

    /// Whether one more frame may go out at monotonic time `now_s`.
    pub fn allow(&mut self, now_s: f64) -> bool {
        if let Some(last) = self.last_s {
            let dt = (now_s - last).max(0.0);
            self.tokens = (self.tokens + dt * self.rate).min(self.rate);
        }
        self.last_s = Some(now_s);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_limit_holds_the_average_and_the_burst() {
        let mut r = RateLimit::new(100.0);
        // A burst of 1000 frames at one instant: one second's worth goes out.
        let burst = (0..1000).filter(|_| r.allow(10.0)).count();
        assert_eq!(burst, 100);
        // Then 10 s of a 1 kHz request stream: 100 frames/s get through.
        let mut sent = 0;
        for k in 1..=10_000 {
            sent += usize::from(r.allow(10.0 + k as f64 * 1e-3));
        }
        assert!((999..=1001).contains(&sent), "{sent}");
    }

    #[test]
    fn canav_dbc_passes_and_another_layout_does_not() {
        let own = Dbc::parse(CANAV_DBC).unwrap();
        check_layout(&own).unwrap();
        // Latitude narrowed to 16 bits: decodes as garbage with canav.dbc.
        let edited = CANAV_DBC.replacen("SG_ Latitude : 0|32@1-", "SG_ Latitude : 0|16@1-", 1);
        assert_ne!(edited, CANAV_DBC, "the edit must hit the Latitude signal");
        let e = check_layout(&Dbc::parse(&edited).unwrap()).unwrap_err();
        assert!(e.contains("CANAV_Position.Latitude"), "{e}");
        let rav4 = Dbc::parse(include_str!(
            "../../dbc/opendbc/toyota_rav4_2017_pt_generated.dbc"
        ))
        .unwrap();
        assert!(check_layout(&rav4).unwrap_err().contains("has no message"));
    }
}
