//! candump `-L` reader/writer: format -> parse round trip over random frames, and fuzz-style
//! robustness (random bytes, truncations and mutations of valid lines never panic).

use std::sync::Arc;

use canav::bus::candump::{format_frame, parse_line, write_frame, CandumpReader, Line};
use canav::bus::{CanFrame, FrameKind};
use proptest::prelude::*;

const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

fn arb_frame() -> impl Strategy<Value = CanFrame> {
    (
        0u64..4_000_000_000_000_000u64, // microseconds since the epoch, up to year 2096
        prop::sample::select(vec!["can0", "can1", "vcan0", "slcan12"]),
        any::<bool>(),
        any::<u32>(),
        0u8..4,
        prop::collection::vec(any::<u8>(), 64),
        0usize..16,
        any::<(bool, bool)>(),
    )
        .prop_map(
            |(us, bus, extended, id, kind, bytes, len_sel, (brs, esi))| {
                let id = if extended {
                    id & 0x1FFF_FFFF
                } else {
                    id & 0x7FF
                };
                let t = (us / 1_000_000) as f64 + (us % 1_000_000) as f64 / 1e6;
                let bus: Arc<str> = Arc::from(bus);
                match kind {
                    0 => CanFrame::new(
                        t,
                        bus,
                        id,
                        extended,
                        FrameKind::Classic,
                        &bytes[..len_sel % 9],
                    ),
                    1 => CanFrame::remote(t, bus, id, extended, (len_sel % 9) as u8),
                    _ => CanFrame::new(
                        t,
                        bus,
                        id,
                        extended,
                        FrameKind::Fd { brs, esi },
                        &bytes[..FD_LENGTHS[len_sel]],
                    ),
                }
                .unwrap()
            },
        )
}

fn parse_frame(line: &str) -> CanFrame {
    match parse_line(line) {
        Ok(Line::Frame(f)) => f,
        other => panic!("{line:?} -> {other:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(5000))]

    #[test]
    fn format_parse_round_trip(f in arb_frame()) {
        let line = format_frame(&f);
        let back = parse_frame(&line);
        prop_assert_eq!(&*back.bus, &*f.bus);
        prop_assert_eq!((back.id, back.extended, back.kind, back.len()), (f.id, f.extended, f.kind, f.len()));
        prop_assert_eq!(back.data(), f.data());
        // Microsecond timestamps survive the f64 round trip exactly as text.
        prop_assert_eq!(format!("{:.6}", back.t), format!("{:.6}", f.t));
        prop_assert_eq!(format_frame(&back), line);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut r = CandumpReader::new(&bytes[..]);
        while r.next_frame().is_some() {}
        let s = r.stats();
        prop_assert_eq!(s.lines, s.frames + s.error_frames + s.empty + s.malformed);
    }

    #[test]
    fn truncations_and_mutations_never_panic(f in arb_frame(), cut in 0usize..200, pos in 0usize..200, b in any::<u8>()) {
        let line = format_frame(&f);
        let cut = cut.min(line.len());
        let _ = parse_line(&line[..cut]);
        let mut bytes = line.into_bytes();
        let pos = pos % bytes.len();
        bytes[pos] = b;
        let mut r = CandumpReader::new(&bytes[..]);
        while r.next_frame().is_some() {}
        let s = r.stats();
        prop_assert_eq!(s.lines, s.frames + s.error_frames + s.empty + s.malformed);
        prop_assert!(s.lines >= 1 && s.lines <= 2);
    }
}

#[test]
fn writer_matches_candump_bytes() {
    let bus: Arc<str> = Arc::from("can0");
    let f = CanFrame::new(
        1436509052.249713,
        bus.clone(),
        0x1D0,
        false,
        FrameKind::Classic,
        &[0, 0x5A, 0x0B, 0],
    )
    .unwrap();
    let mut out = Vec::new();
    write_frame(&mut out, &f).unwrap();
    assert_eq!(out, b"(1436509052.249713) can0 1D0#005A0B00\n");
    let f = CanFrame::new(
        0.000001,
        bus.clone(),
        0x0000_0ABC,
        true,
        FrameKind::Classic,
        &[0xAB],
    )
    .unwrap();
    assert_eq!(format_frame(&f), "(0.000001) can0 00000ABC#AB");
    let f = CanFrame::new(
        5.0,
        bus.clone(),
        0x7,
        false,
        FrameKind::Fd {
            brs: true,
            esi: false,
        },
        &[1, 2],
    )
    .unwrap();
    assert_eq!(format_frame(&f), "(5.000000) can0 007##10102");
    let f = CanFrame::remote(5.0, bus, 0x7, false, 0).unwrap();
    assert_eq!(format_frame(&f), "(5.000000) can0 007#R");
}

#[test]
fn malformed_lines_are_kept_with_numbers_up_to_a_limit() {
    let mut log = String::new();
    for i in 0..250 {
        if i % 2 == 0 {
            log.push_str("(1.000000) can0 123#0011\n");
        } else {
            log.push_str("garbage\n");
        }
    }
    let mut r = CandumpReader::new(log.as_bytes());
    let n = std::iter::from_fn(|| r.next_frame()).count();
    let s = r.stats();
    assert_eq!((n, s.malformed, s.malformed_lines.len()), (125, 125, 100));
    assert_eq!(s.malformed_lines[0].line, 2);
    assert_eq!(s.malformed_lines[99].line, 200);
}
