//! Every opendbc fixture loads, and the loader reports what it compiled.

use std::path::{Path, PathBuf};

use canav::dbc::{ByteOrder, Dbc, MuxRole, ValueKind};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opendbc")
}

fn dbc_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "dbc"))
        .collect();
    files.sort();
    files
}

fn load_all(dir: &Path) -> usize {
    let files = dbc_files(dir);
    assert!(!files.is_empty(), "no DBC files in {}", dir.display());
    for f in &files {
        let dbc = Dbc::from_file(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(!dbc.messages().is_empty(), "{}: no messages", f.display());
        for m in dbc.messages() {
            assert_eq!(
                dbc.message_by_id(m.id(), m.extended()).map(|x| x.name()),
                // Duplicate ids keep the first definition; every id resolves to *a* message.
                Some(
                    dbc.messages()
                        .iter()
                        .find(|x| x.id() == m.id() && x.extended() == m.extended())
                        .unwrap()
                        .name()
                )
            );
            for s in m.signals() {
                assert!(
                    s.end_byte() <= m.size(),
                    "{} {} past the message",
                    m.name(),
                    s.name()
                );
            }
        }
    }
    files.len()
}

#[test]
fn every_bundled_opendbc_file_loads() {
    assert!(load_all(&data_dir()) >= 11);
}

#[test]
fn every_shared_opendbc_fixture_loads_requires_shared() {
    let Some(dir) = crate::common::shared_or_skip("fixtures/opendbc") else {
        return;
    };
    let n = load_all(&dir);
    println!("loaded {n} DBC files from {}", dir.display());
}

#[test]
fn honda_wheel_speeds_compiled_as_declared() {
    let dbc = Dbc::from_file(&data_dir().join("honda_civic_hatchback_ex_2017_can_generated.dbc"))
        .unwrap();
    let m = dbc.message_by_name("WHEEL_SPEEDS").unwrap();
    assert_eq!((m.id(), m.extended(), m.size()), (0x1D0, false, 8));
    let s = m.signal("WHEEL_SPEED_FL").unwrap();
    // SG_ WHEEL_SPEED_FL : 7|15@0+ (0.01,0) [0|250] "kph" EON
    assert_eq!(
        (s.start_bit(), s.size(), s.byte_order(), s.kind()),
        (7, 15, ByteOrder::Motorola, ValueKind::Unsigned)
    );
    assert_eq!(
        (s.factor(), s.offset(), s.min(), s.max(), s.unit()),
        (0.01, 0.0, 0.0, 250.0, "kph")
    );
    assert!(std::ptr::eq(dbc.message_by_id(0x1D0, false).unwrap(), m));
    assert!(dbc.message_by_id(0x1D0, true).is_none());
    // The file has `VAL_ 545 ECON_ON_2 ...` for a signal message 545 does not have (cantools
    // refuses the file for it); canav loads it and says so.
    assert!(dbc
        .load_warnings()
        .iter()
        .any(|w| w.starts_with("VAL_ 545 ECON_ON_2: no such signal")));
}

#[test]
fn extended_ids_and_out_of_range_standard_ids() {
    let ford = Dbc::from_file(&data_dir().join("ford_lincoln_base_pt.dbc")).unwrap();
    // BO_ 2612224016 PARSEDPushPCMtoGWM_ECG: bit 31 set -> 29-bit id 2612224016 - 2^31.
    let m = ford.message_by_name("PARSEDPushPCMtoGWM_ECG").unwrap();
    assert!(m.extended());
    assert_eq!(m.id(), 2_612_224_016 - 0x8000_0000);
    assert!(std::ptr::eq(ford.message_by_id(m.id(), true).unwrap(), m));

    // toyota_2017_ref_pt declares ids such as 1075054137 without the extended flag; they
    // must keep their own id (not alias a 16-bit truncation) and be reported.
    let t = Dbc::from_file(&data_dir().join("toyota_2017_ref_pt.dbc")).unwrap();
    let m = t.message_by_name("BDB1F01_14").unwrap();
    assert_eq!((m.id(), m.extended()), (1_075_054_137, false));
    assert!(t
        .message_by_id(1_075_054_137 & 0xFFFF, false)
        .is_none_or(|x| x.name() != "BDB1F01_14"));
    assert!(t.load_warnings().iter().any(|w| w.contains("BDB1F01_14")));
}

#[test]
fn hyundai_multiplexing_is_recognised() {
    let dbc = Dbc::from_file(&data_dir().join("hyundai_2015_ccan.dbc")).unwrap();
    let m = dbc
        .messages()
        .iter()
        .find(|m| m.signal("LV_GSL_MAP").is_some())
        .unwrap();
    let mux = m.multiplexor().unwrap();
    assert_eq!(m.signals()[mux].name(), "LV_GSL_MAP");
    assert_eq!(m.signal("MAP").unwrap().mux(), MuxRole::Multiplexed(1));
    assert_eq!(m.signal("AMP").unwrap().mux(), MuxRole::Multiplexed(0));
}
