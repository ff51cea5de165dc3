//! Lints of a loaded DBC for `canav dbc check`: things that load but are probably wrong, such
//! as overlapping signals, declared ranges the bits cannot hold, or multiplexer pages the
//! switch cannot select.

use super::load::Dbc;
use super::message::Message;
use super::signal::{MuxRole, Signal, ValueKind};

/// One finding of [`lint`].
#[derive(Debug, Clone, PartialEq)]
pub struct Lint {
    /// The message concerned; empty for database-level findings.
    pub message: String,
    /// The signal concerned, when the finding is about one.
    pub signal: Option<String>,
    pub text: String,
}

impl std::fmt::Display for Lint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.signal {
            Some(s) => write!(f, "{}.{}: {}", self.message, s, self.text),
            None if self.message.is_empty() => f.write_str(&self.text),
            None => write!(f, "{}: {}", self.message, self.text),
        }
    }
}

/// Whether two signals can be present in the same frame.
fn coexist(a: &Signal, b: &Signal) -> bool {
    match (a.mux, b.mux) {
        (MuxRole::Multiplexed(p), MuxRole::Multiplexed(q)) => p == q,
        _ => true,
    }
}

/// A signal's bits in a message of `size` bytes, packed into 64-bit words so that an overlap
/// test is a few ANDs: `dbc check` compares every pair of signals, and a generated DBC can have
/// thousands in one message.
fn bit_mask(size: usize, s: &Signal) -> Vec<u64> {
    let mut bytes = vec![0u8; size.div_ceil(8) * 8];
    s.mark_bits(&mut bytes[..size]);
    bytes
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect()
}

fn overlap(a: &[u64], b: &[u64]) -> bool {
    a.iter().zip(b).any(|(x, y)| x & y != 0)
}

/// Overlap findings listed per message before the rest is summarized in one line.
const MAX_OVERLAP_LINTS: usize = 20;
/// Names listed in one overlap finding.
const MAX_OVERLAP_NAMES: usize = 3;

/// Lints one message.
pub fn lint_message(m: &Message) -> Vec<Lint> {
    let mut out = Vec::new();
    let msg = |text: String| Lint {
        message: m.name.clone(),
        signal: None,
        text,
    };
    let sig = |s: &Signal, text: String| Lint {
        message: m.name.clone(),
        signal: Some(s.name.clone()),
        text,
    };
    if m.size > 8 && !matches!(m.size, 12 | 16 | 20 | 24 | 32 | 48 | 64) {
        out.push(msg(format!(
            "length {} bytes is neither classic CAN (<= 8) nor a CAN FD length",
            m.size
        )));
    }
    if m.signals.is_empty() {
        out.push(msg("has no signals".into()));
    }
    let masks: Vec<Vec<u64>> = m.signals.iter().map(|s| bit_mask(m.size, s)).collect();
    let mut seen_names = std::collections::HashSet::new();
    let (mut overlap_lints, mut overlap_more) = (0usize, 0usize);
    for (i, a) in m.signals.iter().enumerate() {
        if !seen_names.insert(a.name.as_str()) {
            out.push(sig(a, "signal name used twice in this message".into()));
        }
        // One finding per signal, naming the first few later signals it overlaps: the pairs
        // themselves are quadratic in number (5,000 one-bit signals gave 600 MB of output).
        let mut names = Vec::new();
        let mut count = 0usize;
        for (j, b) in m.signals.iter().enumerate().skip(i + 1) {
            if coexist(a, b) && overlap(&masks[i], &masks[j]) {
                count += 1;
                if names.len() < MAX_OVERLAP_NAMES {
                    names.push(b.name.as_str());
                }
            }
        }
        if count > 0 {
            if overlap_lints < MAX_OVERLAP_LINTS {
                overlap_lints += 1;
                let text = match count {
                    1 => format!("overlaps signal {}", names[0]),
                    n if n <= MAX_OVERLAP_NAMES => {
                        format!("overlaps signals {}", names.join(", "))
                    }
                    n => format!("overlaps {n} signals: {}, ...", names.join(", ")),
                };
                out.push(sig(a, text));
            } else {
                overlap_more += 1;
            }
        }
        if a.factor == 0.0 {
            out.push(sig(
                a,
                "factor is 0: every raw value decodes to the offset".into(),
            ));
        }
        if a.min > a.max {
            out.push(sig(
                a,
                format!("minimum {} is above maximum {}", a.min, a.max),
            ));
        }
        if !(a.min == 0.0 && a.max == 0.0)
            && matches!(a.kind, ValueKind::Unsigned | ValueKind::Signed)
        {
            let (lo, hi) = a.raw_range();
            let (p, q) = (lo * a.factor + a.offset, hi * a.factor + a.offset);
            let (plo, phi) = (p.min(q), p.max(q));
            let tol = 1e-9 * plo.abs().max(phi.abs()).max(1.0);
            if a.min < plo - tol || a.max > phi + tol {
                out.push(sig(
                    a,
                    format!(
                        "declared range [{}|{}] exceeds what {} bits can hold [{}|{}]; encoding is limited to the latter",
                        a.min, a.max, a.size, plo, phi
                    ),
                ));
            }
        }
        if let Some((v, _)) = a.value_names.iter().find(|(v, _)| {
            let (lo, hi) = a.raw_range();
            (*v as f64) < lo || (*v as f64) > hi
        }) {
            if matches!(a.kind, ValueKind::Unsigned | ValueKind::Signed) {
                out.push(sig(
                    a,
                    format!("value table entry {v} is outside the raw range"),
                ));
            }
        }
        if let (MuxRole::Multiplexed(p), Some(mi)) = (a.mux, m.multiplexor) {
            let sw = &m.signals[mi];
            if sw.size < 64 && p > (1u64 << sw.size) - 1 {
                out.push(sig(
                    a,
                    format!(
                        "page {p} cannot be selected by the {}-bit switch {}",
                        sw.size, sw.name
                    ),
                ));
            }
        }
    }
    if overlap_more > 0 {
        out.push(msg(format!(
            "{overlap_more} more signals overlap later signals (first {MAX_OVERLAP_LINTS} listed)"
        )));
    }
    if let Some(mi) = m.multiplexor {
        let sw = &m.signals[mi];
        if sw.kind != ValueKind::Unsigned {
            out.push(sig(
                sw,
                "multiplexer switch is not unsigned; pages are matched on its raw bits".into(),
            ));
        }
    }
    out
}

/// Lints a whole database: load warnings first, then each message.
pub fn lint(dbc: &Dbc) -> Vec<Lint> {
    let mut out: Vec<Lint> = dbc
        .load_warnings()
        .iter()
        .map(|w| Lint {
            message: "(load)".into(),
            signal: None,
            text: w.clone(),
        })
        .collect();
    for m in dbc.messages() {
        out.extend(lint_message(m));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const DBC: &str = r#"VERSION ""

BU_: A

BO_ 1 OVERLAP: 2 A
 SG_ X : 0|8@1+ (1,0) [0|255] "" A
 SG_ Y : 4|8@1+ (1,0) [0|255] "" A
 SG_ Z : 12|4@1+ (1,0) [0|100] "" A

BO_ 2 MUXED: 2 A
 SG_ S M : 0|2@1+ (1,0) [0|3] "" A
 SG_ P0 m0 : 8|8@1+ (1,0) [0|0] "" A
 SG_ P1 m1 : 8|8@1+ (1,0) [0|0] "" A
 SG_ P7 m7 : 2|2@1+ (1,0) [0|0] "" A
"#;

    #[test]
    fn finds_overlaps_ranges_and_pages() {
        let dbc = Dbc::parse(DBC).unwrap();
        let lints: Vec<String> = lint(&dbc).iter().map(|l| l.to_string()).collect();
        assert!(
            lints.contains(&"OVERLAP.X: overlaps signal Y".to_string()),
            "{lints:?}"
        );
        assert!(
            lints
                .iter()
                .any(|l| l.starts_with("OVERLAP.Z: declared range [0|100]")),
            "{lints:?}"
        );
        assert!(
            lints
                .iter()
                .any(|l| l.starts_with("MUXED.P7: page 7 cannot be selected")),
            "{lints:?}"
        );
        // Signals on different pages may share bits.
        assert!(
            !lints.iter().any(|l| l.contains("P0: overlaps")),
            "{lints:?}"
        );
        assert_eq!(lints.len(), 3, "{lints:?}");
    }

    /// 5,000 one-bit signals on the 512 bits of a CAN FD frame: every bit carries about ten
    /// signals. Output stays bounded (it was one line per overlapping pair: ~25,000 here, and
    /// quadratic in general) while still naming the first overlaps.
    #[test]
    fn many_overlapping_signals_are_summarized() {
        let mut text = String::from("VERSION \"\"\n\nBU_: A\n\nBO_ 1 BIG: 64 A\n");
        for k in 0..5000 {
            text.push_str(&format!(
                " SG_ S{k} : {}|1@1+ (1,0) [0|1] \"\" A\n",
                k % 512
            ));
        }
        let dbc = Dbc::parse(&text).unwrap();
        let lints: Vec<String> = lint(&dbc).iter().map(|l| l.to_string()).collect();
        let overlaps = lints.iter().filter(|l| l.contains("overlaps")).count();
        assert_eq!(overlaps, MAX_OVERLAP_LINTS, "{lints:?}");
        // S0 shares bit 0 with S512, S1024, ... S4608: nine later signals.
        assert_eq!(
            lints[0],
            "BIG.S0: overlaps 9 signals: S512, S1024, S1536, ..."
        );
        // 5000 - 512 signals have no later twin on their bit; the other 4488 overlap one.
        let summary = lints
            .iter()
            .find(|l| l.contains("more signals overlap"))
            .unwrap();
        assert_eq!(
            summary,
            &format!(
                "BIG: {} more signals overlap later signals (first 20 listed)",
                4488 - 20
            )
        );
        assert!(lints.iter().map(String::len).sum::<usize>() < 10_000);
    }
}
