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

fn overlap(size: usize, a: &Signal, b: &Signal) -> bool {
    let (mut ma, mut mb) = (vec![0u8; size], vec![0u8; size]);
    a.mark_bits(&mut ma);
    b.mark_bits(&mut mb);
    ma.iter().zip(&mb).any(|(x, y)| x & y != 0)
}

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
    for (i, a) in m.signals.iter().enumerate() {
        if m.signals[..i].iter().any(|b| b.name == a.name) {
            out.push(sig(a, "signal name used twice in this message".into()));
        }
        for b in &m.signals[i + 1..] {
            if coexist(a, b) && overlap(m.size, a, b) {
                out.push(sig(a, format!("overlaps signal {}", b.name)));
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
}
