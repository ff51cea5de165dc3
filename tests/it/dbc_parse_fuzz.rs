//! Fuzz-style robustness of DBC loading: truncated and mutated DBC text yields a clear error
//! or a database, never a panic; whatever loads still decodes any frame without panicking.

use canav::dbc::Dbc;
use proptest::prelude::*;

const TEXT: &str = include_str!("../data/cantools/canav_test.dbc");

fn exercise(text: &str) {
    if let Ok(dbc) = Dbc::parse(text) {
        let mut out = Vec::new();
        for m in dbc.messages() {
            for data in [&[0xFFu8; 64][..], &[0u8; 3][..], &[][..]] {
                out.clear();
                let _ = m.decode(data, &mut out);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn truncated_dbc_never_panics(cut in 0usize..TEXT.len()) {
        let cut = (0..=cut).rev().find(|&c| TEXT.is_char_boundary(c)).unwrap_or(0);
        exercise(&TEXT[..cut]);
    }

    #[test]
    fn mutated_dbc_never_panics(edits in prop::collection::vec((0usize..TEXT.len(), prop::sample::select(b"0123456789|@+-:() \n\"xM;".to_vec())), 1..4)) {
        let mut bytes = TEXT.as_bytes().to_vec();
        for (pos, b) in edits {
            bytes[pos] = b;
        }
        if let Ok(text) = std::str::from_utf8(&bytes) {
            exercise(text);
        }
    }
}
