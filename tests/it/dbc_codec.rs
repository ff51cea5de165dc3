//! Decode/encode of hand-worked frames of `tests/data/cantools/canav_test.dbc` (floats, Motorola
//! at odd offsets, multiplexing, 29-bit ids, short and 64-byte messages) and the error paths.
//! Every expected value below is derived by hand in the comment next to it.

use std::path::Path;

use canav::dbc::{Dbc, DecodeError, EncodeError, RangeCheck};

fn dbc() -> Dbc {
    Dbc::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cantools/canav_test.dbc"),
    )
    .unwrap()
}

fn decode(dbc: &Dbc, name: &str, data: &[u8]) -> Vec<(String, f64)> {
    let m = dbc.message_by_name(name).unwrap();
    let mut out = Vec::new();
    m.decode(data, &mut out).unwrap();
    out.into_iter()
        .map(|(i, v)| (m.signals()[i].name().to_string(), v))
        .collect()
}

fn get(vals: &[(String, f64)], name: &str) -> Option<f64> {
    vals.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
}

#[test]
fn multiplexed_pages() {
    let db = dbc();
    // Byte 0 = 0x11: PAGE (Motorola 7|4) = high nibble 1, COUNTER (3|4) = low nibble 1.
    // P1_YAW (Motorola 13|11, signed): bytes 1..2 = 0x1234 = 0001_0010_0011_0100, the 11 bits
    // from position 2 are 010_0100_0110 = 582 -> 582 * 0.05 = 29.1. P1_FLAG = bit 40 = 0.
    let v = decode(&db, "MUXED", &[0x11, 0x12, 0x34, 0x56, 0x78, 0, 0, 0x80]);
    let names: Vec<&str> = v.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["PAGE", "COUNTER", "P1_YAW", "P1_FLAG", "ALWAYS"]);
    assert_eq!(get(&v, "PAGE"), Some(1.0));
    assert_eq!(get(&v, "COUNTER"), Some(1.0));
    assert!((get(&v, "P1_YAW").unwrap() - 29.1).abs() < 1e-12);
    assert_eq!(get(&v, "ALWAYS"), Some(256.0)); // 0x80 * 2
                                                // Page 0: P0_SPEED = 0x1234 * 0.01 = 46.6; P0_TEMP = int8(0xF6) - 40 = -10 - 40 = -50.
    let v = decode(&db, "MUXED", &[0x05, 0x12, 0x34, 0, 0xF6, 0, 0, 0]);
    assert_eq!(
        v.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        ["PAGE", "COUNTER", "P0_SPEED", "P0_TEMP", "ALWAYS"]
    );
    assert!((get(&v, "P0_SPEED").unwrap() - 46.6).abs() < 1e-12);
    assert_eq!(get(&v, "P0_TEMP"), Some(-50.0));
    // Page 7 is not defined: only the plain signals remain.
    let m = db.message_by_name("MUXED").unwrap();
    let v = decode(&db, "MUXED", &[0x70, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(v.len(), 3);
    assert_eq!(
        m.decode_signal(m.signal_index("P0_SPEED").unwrap(), &[0x70; 8]),
        Ok(None)
    );
    assert_eq!(m.active_page(&[0x70; 8]), Ok(Some(7)));
}

#[test]
fn floats_intel_and_motorola() {
    let db = dbc();
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&1.5f32.to_le_bytes());
    // F32_MOTO starts at bit 39 = MSB of byte 4: bytes 4..8 big-endian; physical = f*0.5 + 10.
    data[4..].copy_from_slice(&(-3.25f32).to_be_bytes());
    let v = decode(&db, "FLOATS", &data);
    assert_eq!(get(&v, "F32_INTEL"), Some(1.5));
    assert_eq!(get(&v, "F32_MOTO"), Some(-3.25 * 0.5 + 10.0));
    let v = decode(&db, "DOUBLE", &std::f64::consts::PI.to_le_bytes());
    assert_eq!(get(&v, "F64"), Some(std::f64::consts::PI));
    let v = decode(&db, "DOUBLE_MOTO", &(-1e300f64).to_be_bytes());
    assert_eq!(get(&v, "F64_M"), Some(-1e300));

    let m = db.message_by_name("FLOATS").unwrap();
    let frame = m
        .encode(&[("F32_INTEL", 1.5), ("F32_MOTO", -3.25 * 0.5 + 10.0)])
        .unwrap();
    assert_eq!(frame, data);
    assert!(matches!(
        m.encode(&[("F32_INTEL", f64::NAN)]),
        Err(EncodeError::NotFinite { .. })
    ));
    // [0|0] on a float signal: the range is that of binary32.
    assert!(
        matches!(m.encode(&[("F32_INTEL", 1e39)]), Err(EncodeError::OutOfRange { max, .. }) if max == f64::from(f32::MAX))
    );
    let i = m.signal_index("F32_INTEL").unwrap();
    assert!(matches!(
        m.encode_with(&[(i, 1e39)], &mut [0; 8], RangeCheck::RawOnly),
        Err(EncodeError::RawOverflow { .. })
    ));
}

#[test]
fn extended_short_and_fd_messages() {
    let db = dbc();
    // BO_ 2566844926 = 0x80000000 | 0x18FEF1FE.
    let m = db.message_by_id(0x18FE_F1FE, true).unwrap();
    assert_eq!(m.name(), "EXT_29BIT");
    assert!(db.message_by_id(0x18FE_F1FE, false).is_none());
    // EXT_A = 0x211 (bits 0..11 of 11 22) = 529 * 0.25 - 100 = 32.25;
    // EXT_B = bits 12..23 = 0x332 = 818 (positive as 12-bit signed);
    // EXT_C Motorola 37|14: pos_msb = 4*8+2 = 34, bits 34..47 of 55 66 = 01_0101_0110_0110
    //       = 0x1566 = 5478 -> * -0.5 = -2739.
    let v = decode(&db, "EXT_29BIT", &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66]);
    assert_eq!(
        v.iter().map(|(_, x)| *x).collect::<Vec<_>>(),
        [32.25, 818.0, -2739.0]
    );

    // SHORT3: S_MOTO_ODD Motorola 5|11 signed: pos 2..12 of AB 12 = 10_1010_1100_01 -> bits
    // "10101100010" = 0x562 = 1378 -> 1378 - 2048 = -670 -> -67.0. S_GEAR = 0xFF & 7 = 7.
    let v = decode(&db, "SHORT3", &[0xAB, 0x12, 0xFF]);
    assert!((get(&v, "S_MOTO_ODD").unwrap() + 67.0).abs() < 1e-12);
    let m = db.message_by_name("SHORT3").unwrap();
    assert_eq!(m.signal("S_GEAR").unwrap().value_name(3), Some("D"));
    assert_eq!(m.signal("S_GEAR").unwrap().value_name(5), None);
    let mut out = Vec::new();
    assert_eq!(
        m.decode(&[0xAB, 0x12], &mut out),
        Err(DecodeError::TooShort {
            message: "SHORT3".into(),
            need: 3,
            got: 2
        })
    );
    assert!(out.is_empty());

    let mut data = [0u8; 64];
    data[0] = 0x34;
    data[1] = 0x12;
    data[61] = 0xAB;
    data[62] = 0xCD;
    data[63] = 0xEF;
    let v = decode(&db, "FD64", &data);
    assert_eq!(get(&v, "FD_FIRST"), Some(4660.0));
    assert_eq!(get(&v, "FD_LAST"), Some(f64::from(0xAB_CDEF)));
    assert_eq!(get(&v, "FD_MID"), Some(0.0));
}

#[test]
fn wide_unsigned_64_bit() {
    let db = dbc();
    let m = db.message_by_name("WIDE64").unwrap();
    let mut raw = Vec::new();
    m.decode_raw(&[0xFF; 8], &mut raw).unwrap();
    assert_eq!(raw, [(0, u64::MAX)]);
    let mut buf = [0u8; 8];
    m.encode_raw(&raw, &mut buf).unwrap();
    assert_eq!(buf, [0xFF; 8]);
}

#[test]
fn encoding_rounds_and_checks_ranges() {
    let db = dbc();
    let m = db.message_by_name("MUXED").unwrap();
    // P0_SPEED 46.604 -> raw round(4660.4) = 4660 = 0x1234; PAGE 0 selected by default.
    let f = m
        .encode(&[("P0_SPEED", 46.604), ("P0_TEMP", -50.0), ("COUNTER", 9.0)])
        .unwrap();
    assert_eq!(f, [0x09, 0x12, 0x34, 0, 0xF6, 0, 0, 0]);
    // Range [-168|87] on P0_TEMP.
    assert!(matches!(
        m.encode(&[("P0_TEMP", 88.0)]),
        Err(EncodeError::OutOfRange { .. })
    ));
    assert!(m.encode(&[("P0_TEMP", 87.0)]).is_ok());
    // Signals of another page are refused.
    assert_eq!(
        m.encode(&[("PAGE", 0.0), ("P1_YAW", 1.0)]),
        Err(EncodeError::WrongMuxPage {
            signal: "P1_YAW".into(),
            page: 1,
            active: 0
        })
    );
    let f = m
        .encode(&[("PAGE", 1.0), ("P1_YAW", -0.05), ("P1_FLAG", 1.0)])
        .unwrap();
    // P1_YAW raw -1 = 0x7FF over positions 10..20: byte1 bits 5..0 and byte2 bits 7..3.
    assert_eq!(f, [0x10, 0x3F, 0xF8, 0, 0, 0x01, 0, 0]);
    assert!(matches!(
        m.encode(&[("NOPE", 1.0)]),
        Err(EncodeError::UnknownSignal { .. })
    ));

    // [0|0] means "the raw range": EXT_B is 12-bit signed, so [-2048, 2047].
    let e = db.message_by_name("EXT_29BIT").unwrap();
    assert!(e.encode(&[("EXT_B", 2047.0)]).is_ok());
    assert!(matches!(
        e.encode(&[("EXT_B", 2048.0)]),
        Err(EncodeError::OutOfRange { .. })
    ));
    // Negative factor: EXT_C in [-8191.5|0] -> raw 16383 for -8191.5.
    let f = e.encode(&[("EXT_C", -8191.5)]).unwrap();
    let mut out = Vec::new();
    e.decode(&f, &mut out).unwrap();
    assert_eq!(out[2], (2, -8191.5));

    // Outside the declared range but inside the raw range: only RawOnly accepts it.
    let i = m.signal_index("P0_SPEED").unwrap();
    let mut buf = [0u8; 8];
    assert!(m
        .encode_with(&[(i, 700.0)], &mut buf, RangeCheck::RawOnly)
        .is_err());
    let t = m.signal_index("P0_TEMP").unwrap();
    assert!(m.encode_indexed(&[(t, -150.0)], &mut buf).is_ok());
    assert!(m.encode_indexed(&[(t, -169.0)], &mut buf).is_err());
    assert!(m
        .encode_with(&[(t, -168.0)], &mut buf, RangeCheck::RawOnly)
        .is_ok());
    assert!(m
        .encode_with(&[(t, -169.0)], &mut buf, RangeCheck::RawOnly)
        .is_err());
    // A failed encode leaves the buffer untouched.
    let before = buf;
    assert!(m.encode_indexed(&[(t, 0.0), (i, 1e9)], &mut buf).is_err());
    assert_eq!(buf, before);
    assert!(matches!(
        m.encode_indexed(&[(t, 0.0)], &mut [0u8; 4]),
        Err(EncodeError::BufferTooShort { .. })
    ));
}

#[test]
fn syntax_errors_are_errors() {
    assert!(Dbc::parse("BO_ 12 X: 8 Y\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" Z\nSG_ broken").is_err());
    assert!(Dbc::from_file(Path::new("/nonexistent.dbc")).is_err());
    // A signal that does not fit its message is rejected with its name.
    let e =
        Dbc::parse("VERSION \"\"\n\nBU_:\n\nBO_ 1 M: 2 X\n SG_ S : 15|16@1+ (1,0) [0|0] \"\" X\n")
            .unwrap_err();
    assert!(e.to_string().contains("S"), "{e}");
}
