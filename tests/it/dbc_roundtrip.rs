//! Property tests of the codec over every message of the DBC files compared with cantools:
//! - encode(decode(frame)) reproduces the frame bit-exactly on the bits covered by the signals
//!   of the frame's active multiplexer page;
//! - decode(encode(value)) returns the value quantized to the signal's factor.

use std::path::Path;
use std::sync::OnceLock;

use canav::dbc::{Dbc, Message, MuxRole, RangeCheck, Signal, ValueKind};
use proptest::prelude::*;

const FILES: [&str; 7] = [
    "opendbc/toyota_rav4_2017_pt_generated.dbc",
    "opendbc/toyota_adas.dbc",
    "opendbc/honda_civic_hatchback_ex_2017_can_generated.dbc",
    "opendbc/hyundai_2015_ccan.dbc",
    "opendbc/ESR.dbc",
    "opendbc/ford_fusion_2018_adas.dbc",
    "cantools/canav_test.dbc",
];

fn dbcs() -> &'static [Dbc] {
    static DBCS: OnceLock<Vec<Dbc>> = OnceLock::new();
    DBCS.get_or_init(|| {
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        FILES
            .iter()
            .map(|f| Dbc::from_file(&base.join(f)).unwrap())
            .collect()
    })
}

fn messages() -> &'static [&'static Message] {
    static MSGS: OnceLock<Vec<&'static Message>> = OnceLock::new();
    MSGS.get_or_init(|| dbcs().iter().flat_map(|d| d.messages()).collect())
}

/// (message, signal index) for every signal of every file.
fn signals() -> &'static [(&'static Message, usize)] {
    static SIGS: OnceLock<Vec<(&'static Message, usize)>> = OnceLock::new();
    SIGS.get_or_init(|| {
        messages()
            .iter()
            .flat_map(|m| (0..m.signals().len()).map(move |i| (*m, i)))
            .collect()
    })
}

/// Whether every raw value survives raw -> physical f64 -> raw. Integer signals wider than
/// f64's 53-bit mantissa do not, nor do IEEE signals with a non-identity factor/offset
/// (`x * 0.5 + 10` rounds away the low bits of a small `x`); those round-trip through the
/// raw API instead.
fn exact_in_f64(s: &Signal) -> bool {
    match s.kind() {
        ValueKind::Float32 | ValueKind::Float64 => s.factor() == 1.0 && s.offset() == 0.0,
        _ => s.size() <= 53,
    }
}

#[test]
fn the_files_cover_what_the_properties_need() {
    let sigs = signals();
    assert!(sigs.len() > 2000);
    let has = |f: &dyn Fn(&Signal) -> bool| sigs.iter().any(|(m, i)| f(&m.signals()[*i]));
    assert!(has(&|s| s.kind() == ValueKind::Signed));
    assert!(has(&|s| s.kind() == ValueKind::Float32));
    assert!(has(&|s| s.kind() == ValueKind::Float64));
    assert!(has(&|s| matches!(s.mux(), MuxRole::Multiplexed(_))));
    assert!(has(
        &|s| s.byte_order() == canav::dbc::ByteOrder::Motorola && s.start_bit() % 8 != 7
    ));
    assert!(messages().iter().any(|m| m.extended()));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn encode_of_decode_is_bit_exact(k in any::<prop::sample::Index>(), bytes in prop::collection::vec(any::<u8>(), 64)) {
        let m = messages()[k.index(messages().len())];
        let frame = &bytes[..m.size()];
        let page = m.active_page(frame).unwrap();
        let mut phys = Vec::new();
        m.decode(frame, &mut phys).unwrap();
        // NaN payloads are not representable as a physical value to encode.
        prop_assume!(phys.iter().all(|(_, v)| !v.is_nan()));
        let (exact, wide): (Vec<_>, Vec<_>) = phys.into_iter().partition(|(i, _)| exact_in_f64(&m.signals()[*i]));
        let mut buf = vec![0u8; m.size()];
        m.encode_with(&exact, &mut buf, RangeCheck::RawOnly).unwrap();
        let mut raw = Vec::new();
        m.decode_raw(frame, &mut raw).unwrap();
        raw.retain(|(i, _)| wide.iter().any(|(j, _)| i == j));
        m.encode_raw(&raw, &mut buf).unwrap();
        let mask = m.covered_bits(page);
        for b in 0..m.size() {
            prop_assert_eq!(buf[b] & mask[b], frame[b] & mask[b], "{} byte {} page {:?}", m.name(), b, page);
            prop_assert_eq!(buf[b] & !mask[b], 0);
        }
    }

    #[test]
    fn decode_of_encode_quantizes(k in any::<prop::sample::Index>(), u in 0.0f64..=1.0) {
        let (m, i) = signals()[k.index(signals().len())];
        let s = &m.signals()[i];
        let (dlo, dhi) = s.encode_range();
        let (rlo, rhi) = s.raw_range();
        let (a, b) = (rlo * s.factor() + s.offset(), rhi * s.factor() + s.offset());
        let (lo, hi) = (dlo.max(a.min(b)), dhi.min(a.max(b)));
        prop_assume!(lo <= hi && s.factor() != 0.0 && (s.size() <= 53 || s.kind() == ValueKind::Float64));
        let v = lo * (1.0 - u) + hi * u;
        let mut buf = vec![0u8; m.size()];
        if let (MuxRole::Multiplexed(p), Some(mux)) = (s.mux(), m.multiplexor()) {
            let ms = &m.signals()[mux];
            m.encode_with(&[(mux, p as f64 * ms.factor() + ms.offset())], &mut buf, RangeCheck::RawOnly).unwrap();
        }
        m.encode_indexed(&[(i, v)], &mut buf).unwrap();
        let back = m.decode_signal(i, &buf).unwrap().unwrap();
        let scaled = (v - s.offset()) / s.factor();
        let expected = match s.kind() {
            ValueKind::Float32 => f64::from(scaled as f32) * s.factor() + s.offset(),
            ValueKind::Float64 => scaled * s.factor() + s.offset(),
            _ => scaled.round() * s.factor() + s.offset(),
        };
        let tol = 1e-9 * expected.abs().max(s.factor().abs());
        prop_assert!((back - expected).abs() <= tol, "{}.{}: {} -> {} expected {}", m.name(), s.name(), v, back, expected);
        // Never further than half a step from the value asked for.
        if !matches!(s.kind(), ValueKind::Float32 | ValueKind::Float64) {
            prop_assert!((back - v).abs() <= 0.5 * s.factor().abs() * (1.0 + 1e-9));
        }
    }
}

/// Re-encodes one frame from its decoded values and compares the covered bits.
fn reencode_matches(m: &Message, frame: &[u8]) -> Result<(), String> {
    let page = m.active_page(frame).map_err(|e| e.to_string())?;
    let mut phys = Vec::new();
    m.decode(frame, &mut phys).map_err(|e| e.to_string())?;
    if phys.iter().any(|(_, v)| v.is_nan()) {
        return Ok(());
    }
    let (exact, wide): (Vec<_>, Vec<_>) = phys
        .into_iter()
        .partition(|(i, _)| exact_in_f64(&m.signals()[*i]));
    let mut buf = vec![0u8; m.size()];
    m.encode_with(&exact, &mut buf, RangeCheck::RawOnly)
        .map_err(|e| e.to_string())?;
    let mut raw = Vec::new();
    m.decode_raw(frame, &mut raw).map_err(|e| e.to_string())?;
    raw.retain(|(i, _)| wide.iter().any(|(j, _)| i == j));
    m.encode_raw(&raw, &mut buf).map_err(|e| e.to_string())?;
    let mask = m.covered_bits(page);
    for b in 0..m.size() {
        if buf[b] & mask[b] != frame[b] & mask[b] || buf[b] & !mask[b] != 0 {
            return Err(format!(
                "{} byte {b} page {page:?}: {:02X?} -> {:02X?}",
                m.name(),
                frame,
                buf
            ));
        }
    }
    Ok(())
}

/// Deterministic complement of the property tests: every message with fixed bit patterns on
/// every multiplexer page, every signal at both ends and the middle of its encodable range.
#[test]
fn every_message_and_signal_round_trips() {
    let mut failures = Vec::new();
    let mut checked = 0;
    for m in messages() {
        let pages: Vec<Option<u64>> = match m.multiplexor() {
            None => vec![None],
            Some(_) => {
                let mut p: Vec<u64> = m
                    .signals()
                    .iter()
                    .filter_map(|s| match s.mux() {
                        MuxRole::Multiplexed(p) => Some(p),
                        _ => None,
                    })
                    .collect();
                p.sort();
                p.dedup();
                p.into_iter().map(Some).collect()
            }
        };
        for page in pages {
            for pattern in [0x00u8, 0xFF, 0x55, 0xAA, 0x0F, 0xF0] {
                let mut frame = vec![pattern; m.size()];
                if let (Some(p), Some(mux)) = (page, m.multiplexor()) {
                    let ms = &m.signals()[mux];
                    m.encode_with(
                        &[(mux, p as f64 * ms.factor() + ms.offset())],
                        &mut frame,
                        RangeCheck::RawOnly,
                    )
                    .unwrap();
                    assert_eq!(m.active_page(&frame).unwrap(), Some(p));
                }
                checked += 1;
                if let Err(e) = reencode_matches(m, &frame) {
                    failures.push(e);
                }
            }
        }
        for (i, s) in m.signals().iter().enumerate() {
            let Some((lo, hi)) = s.encodable_range() else {
                continue;
            };
            if s.factor() == 0.0 || !exact_in_f64(s) && s.kind() != ValueKind::Float64 {
                continue;
            }
            for v in [lo, hi, 0.5 * (lo + hi)] {
                let mut buf = vec![0u8; m.size()];
                if let (MuxRole::Multiplexed(p), Some(mux)) = (s.mux(), m.multiplexor()) {
                    let ms = &m.signals()[mux];
                    m.encode_with(
                        &[(mux, p as f64 * ms.factor() + ms.offset())],
                        &mut buf,
                        RangeCheck::RawOnly,
                    )
                    .unwrap();
                }
                checked += 1;
                match m.encode_indexed(&[(i, v)], &mut buf) {
                    Ok(()) => {
                        let back = m.decode_signal(i, &buf).unwrap().unwrap();
                        let step = if matches!(s.kind(), ValueKind::Float32 | ValueKind::Float64) {
                            1e-6 * v.abs()
                        } else {
                            0.5 * s.factor().abs() * (1.0 + 1e-9)
                        };
                        if (back - v).abs() > step {
                            failures.push(format!("{}.{}: {v} -> {back}", m.name(), s.name()));
                        }
                    }
                    Err(e) => failures.push(format!("{}.{}: {v}: {e}", m.name(), s.name())),
                }
            }
        }
    }
    println!(
        "{checked} frames/values checked, {} failures",
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "{:#?}",
        &failures[..failures.len().min(20)]
    );
}
