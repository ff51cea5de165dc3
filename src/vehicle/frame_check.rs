//! End-to-end checks of the car's own frames: the `CHECKSUM` and `COUNTER` signals that
//! opendbc DBCs declare (issue 11 item 4).
//!
//! Which checksum a DBC uses follows opendbc's rule (`opendbc/can/dbc.py`,
//! `get_checksum_state`): files named `toyota_*` / `lexus_*` use the Toyota sum, `honda_*` /
//! `acura_*` the Honda nibble sum, and the signal must be called exactly `CHECKSUM` with the
//! layout opendbc asserts (Toyota: 8 bits in the last byte, start bit ≡ 7 mod 8; Honda: 4 bits,
//! start bit ≡ 3 mod 8). The algorithms are opendbc's `toyota_checksum` / `honda_checksum`
//! (`opendbc/can/car_specific.cc`), computed over the frame's bytes as received:
//!
//! - Toyota: (DLC + Σ id bytes + Σ data bytes except the last) mod 256.
//! - Honda: (8 − Σ id nibbles − Σ data nibbles, the checksum nibble excluded, + 3 if extended)
//!   mod 16.
//!
//! A `COUNTER` signal (any DBC) must advance by one per frame, modulo its width. A lost frame
//! breaks that once and is not the frame's fault, so — as opendbc's parser does
//! (`MAX_BAD_COUNTER`) — a leaky score goes up by one per discontinuity and down by one per
//! good step, and frames are dropped only while it is at the maximum: a stream whose counter
//! keeps breaking (frames injected between the real ones, replayed frames) is refused, a log
//! that lost 5 % of its frames is not. A message silent for more than
//! [`COUNTER_RESYNC_S`] (a logger gap, a bus that went quiet) resynchronizes: continuity across
//! a gap says nothing (the real Honda log has gaps of 1.0, 6.7 and 1.5 s).
//!
//! Only the messages a vehicle profile reads are checked: a checksum layout that differs on
//! another model year of a message canav does not use must not drop anything.

use std::path::Path;

use crate::dbc::{ByteOrder, Message, Payload};

/// opendbc's `MAX_BAD_COUNTER`.
pub const MAX_BAD_COUNTER: u8 = 5;

/// After this much silence of a message its counter starts over, s.
pub const COUNTER_RESYNC_S: f64 = 0.5;

/// A checksum algorithm opendbc defines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChecksumKind {
    Toyota,
    Honda,
}

impl ChecksumKind {
    /// The algorithm of a DBC file, from its name as opendbc decides it.
    pub fn for_dbc(path: &Path) -> Option<ChecksumKind> {
        let name = path.file_name()?.to_str()?;
        if name.starts_with("toyota_") || name.starts_with("lexus_") {
            Some(ChecksumKind::Toyota)
        } else if name.starts_with("honda_") || name.starts_with("acura_") {
            Some(ChecksumKind::Honda)
        } else {
            None
        }
    }

    /// (width in bits, start bit mod 8) opendbc requires of the `CHECKSUM` signal.
    fn layout(self) -> (u32, u32) {
        match self {
            ChecksumKind::Toyota => (8, 7),
            ChecksumKind::Honda => (4, 3),
        }
    }

    /// The checksum of a frame as the sender computes it.
    pub fn compute(self, id: u32, extended: bool, data: &[u8]) -> u64 {
        match self {
            ChecksumKind::Toyota => u64::from(toyota_checksum(id, data)),
            ChecksumKind::Honda => u64::from(honda_checksum(id, extended, data)),
        }
    }
}

/// opendbc `toyota_checksum`.
pub fn toyota_checksum(id: u32, data: &[u8]) -> u8 {
    let mut s = data.len() as u32;
    let mut a = id;
    while a != 0 {
        s = s.wrapping_add(a & 0xFF);
        a >>= 8;
    }
    if let Some((_, body)) = data.split_last() {
        for &b in body {
            s = s.wrapping_add(u32::from(b));
        }
    }
    (s & 0xFF) as u8
}

/// [`toyota_checksum`] of a classic payload of `len` ≤ 8 bytes given as its zero-padded
/// little-endian word: the bytes but the last summed in two multiplies instead of a byte loop
/// (600 k checked frames on the 31-min drive). Each 16-bit lane of the pairwise sums holds at
/// most 2 · 255, so the lanes' total (≤ 7 · 255) is exact in the top lane of the product.
/// `tests::word_checksum_is_opendbc_sum`.
pub fn toyota_checksum_classic(id: u32, len: usize, le: u64) -> u8 {
    // The bytes but the last (len - 1 ≤ 7 of them, so the shift is 8 or more).
    let body = match len {
        0 | 1 => 0,
        n => le & (u64::MAX >> (64 - 8 * (n.min(8) - 1))),
    };
    let pairs = (body & 0x00FF_00FF_00FF_00FF) + ((body >> 8) & 0x00FF_00FF_00FF_00FF);
    let sum = pairs.wrapping_mul(0x0001_0001_0001_0001) >> 48;
    let ids = id.to_le_bytes().iter().map(|&b| u32::from(b)).sum::<u32>();
    ((len as u32).wrapping_add(ids).wrapping_add(sum as u32) & 0xFF) as u8
}

/// opendbc `honda_checksum` (the checksum is the low nibble of the last byte).
pub fn honda_checksum(id: u32, extended: bool, data: &[u8]) -> u8 {
    let mut s: i64 = 0;
    let mut a = id;
    while a != 0 {
        s += i64::from(a & 0xF);
        a >>= 4;
    }
    let n = data.len();
    for (i, &b) in data.iter().enumerate() {
        let x = if i + 1 == n { b >> 4 } else { b };
        s += i64::from(x & 0xF) + i64::from(x >> 4);
    }
    let mut s = 8 - s;
    if extended {
        s += 3;
    }
    (s.rem_euclid(16)) as u8
}

/// Why a frame failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckFailure {
    Checksum,
    /// Dropped: the counter score is at [`MAX_BAD_COUNTER`].
    Counter,
}

/// The checks of one message, with its counter state.
#[derive(Debug, Clone)]
pub struct MessageCheck {
    checksum: Option<(ChecksumKind, usize)>,
    counter: Option<(usize, u32)>,
    last_counter: Option<u64>,
    last_t: f64,
    bad: u8,
    /// Counter discontinuities seen (every one, dropped or not).
    pub counter_jumps: u64,
}

impl MessageCheck {
    /// The checks `msg` supports, or `None` when it has neither a verifiable checksum nor a
    /// counter. `kind` is the DBC's checksum algorithm (see [`ChecksumKind::for_dbc`]).
    pub fn for_message(msg: &Message, kind: Option<ChecksumKind>) -> Option<MessageCheck> {
        let checksum = kind.and_then(|k| {
            let i = msg.signal_index("CHECKSUM")?;
            let s = &msg.signals()[i];
            let (width, start_mod) = k.layout();
            (s.size() == width
                && s.start_bit() % 8 == start_mod
                && s.byte_order() == ByteOrder::Motorola
                && s.mux() == crate::dbc::MuxRole::Plain)
                .then_some((k, i))
        });
        let counter = msg.signal_index("COUNTER").and_then(|i| {
            let s = &msg.signals()[i];
            (s.size() >= 1 && s.size() <= 32 && s.mux() == crate::dbc::MuxRole::Plain)
                .then_some((i, s.size()))
        });
        (checksum.is_some() || counter.is_some()).then_some(MessageCheck {
            checksum,
            counter,
            last_counter: None,
            last_t: f64::NEG_INFINITY,
            bad: 0,
            counter_jumps: 0,
        })
    }

    pub fn has_checksum(&self) -> bool {
        self.checksum.is_some()
    }

    pub fn has_counter(&self) -> bool {
        self.counter.is_some()
    }

    /// Checks one frame of this message received at `t` (`data` as received).
    ///
    /// Inlined into the decoder's frame loop (600 k checked frames on the 31-min drive): as a
    /// call it took its payload through memory and saved registers, ≈ 25 of its ≈ 130
    /// instructions (callgrind).
    #[inline]
    pub fn check(
        &mut self,
        msg: &Message,
        t: f64,
        id: u32,
        extended: bool,
        payload: &Payload<'_>,
    ) -> Result<(), CheckFailure> {
        let data = payload.data();
        if let Some((k, i)) = self.checksum {
            let got = msg.signals()[i].raw_bits_in(payload);
            // The Toyota sum covers "all bytes but the last": it is only defined when the
            // checksum is that last byte (a short frame is a decode error, reported as such).
            if let Some(got) = got {
                let want = match k {
                    ChecksumKind::Toyota if data.len() <= 8 => {
                        u64::from(toyota_checksum_classic(id, data.len(), payload.le_word()))
                    }
                    _ => k.compute(id, extended, data),
                };
                if got != want {
                    return Err(CheckFailure::Checksum);
                }
            }
        }
        if let Some((i, width)) = self.counter {
            if let Some(v) = msg.signals()[i].raw_bits_in(payload) {
                if !(t >= self.last_t && t - self.last_t <= COUNTER_RESYNC_S) {
                    self.last_counter = None;
                    self.bad = 0;
                }
                self.last_t = t;
                let modulo = 1u64 << width;
                if let Some(last) = self.last_counter {
                    // `% modulo` as a mask: the modulus is a power of two.
                    if (last + 1) & (modulo - 1) != v {
                        self.counter_jumps += 1;
                        self.bad = (self.bad + 1).min(MAX_BAD_COUNTER);
                    } else {
                        self.bad = self.bad.saturating_sub(1);
                    }
                }
                self.last_counter = Some(v);
                if self.bad >= MAX_BAD_COUNTER {
                    return Err(CheckFailure::Counter);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbc::Dbc;

    /// Frames copied from the real logs in `../shared` (RAV4 comma2k19 drive, Honda Civic log);
    /// the expected checksum is the byte/nibble the car itself sent.
    #[test]
    fn opendbc_algorithms_reproduce_frames_the_cars_sent() {
        // RAV4 `(1533226488.230570) can0 0B4#000000001D0B7A5E` (SPEED) and
        // `(1533226488.250521) can0 262#000000026B` (EPS_STATUS, 5 bytes).
        let d = [0x00, 0x00, 0x00, 0x00, 0x1D, 0x0B, 0x7A, 0x5E];
        assert_eq!(toyota_checksum(0xB4, &d), 0x5E);
        assert_eq!(
            toyota_checksum(0x262, &[0x00, 0x00, 0x00, 0x02, 0x6B]),
            0x6B
        );
        // Honda `(1674148739.281785) can0 1D0#000000000000000A` (WHEEL_SPEEDS, at rest) and
        // `(1674148739.255617) can0 094#8064880A06000CC1` (KINEMATICS): the low nibble.
        assert_eq!(
            honda_checksum(0x1D0, false, &[0, 0, 0, 0, 0, 0, 0, 0x0A]),
            0x0A
        );
        let d = [0x80, 0x64, 0x88, 0x0A, 0x06, 0x00, 0x0C, 0xC1];
        assert_eq!(honda_checksum(0x094, false, &d), 0x1);
        // Extended frames add 3 (opendbc), worked by hand from the frame above.
        assert_eq!(honda_checksum(0x094, true, &d), 0x4);
    }

    proptest::proptest! {
        /// The word form of the Toyota sum is opendbc's byte loop, for every classic length.
        #[test]
        fn word_checksum_is_opendbc_sum(
            id in 0u32..0x2000_0000,
            data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..=8),
        ) {
            proptest::prop_assert_eq!(
                toyota_checksum_classic(id, data.len(), Payload::new(&data).le_word()),
                toyota_checksum(id, &data)
            );
        }

        /// `Signal::raw_bits_in` (from the payload's words) is `Signal::raw_bits`: every signal
        /// of the RAV4 and Honda DBCs on payloads of any length up to 12 bytes.
        #[test]
        fn word_raw_bits_are_raw_bits(
            data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..=12),
        ) {
            static DBCS: std::sync::OnceLock<Vec<Dbc>> = std::sync::OnceLock::new();
            let dbcs = DBCS.get_or_init(|| {
                let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/opendbc");
                ["toyota_rav4_2017_pt_generated.dbc", "toyota_adas.dbc",
                 "honda_civic_hatchback_ex_2017_can_generated.dbc"]
                    .iter()
                    .map(|f| Dbc::from_file(&dir.join(f)).expect("repository DBC"))
                    .collect()
            });
            let payload = Payload::new(&data);
            for m in dbcs.iter().flat_map(|d| d.messages()) {
                for s in m.signals() {
                    proptest::prop_assert_eq!(
                        s.raw_bits_in(&payload),
                        s.raw_bits(&data),
                        "{}.{}",
                        m.name(),
                        s.name()
                    );
                }
            }
        }
    }

    fn dbc() -> Dbc {
        Dbc::parse(
            "VERSION \"\"\nBO_ 100 M: 8 X\n SG_ V : 7|16@0+ (1,0) [0|0] \"\" X\n SG_ COUNTER : 55|8@0+ (1,0) [0|255] \"\" X\n SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] \"\" X\n",
        )
        .expect("dbc")
    }

    fn frame(v: u16, counter: u8) -> [u8; 8] {
        let mut d = [0u8; 8];
        d[0] = (v >> 8) as u8;
        d[1] = v as u8;
        d[6] = counter;
        d[7] = toyota_checksum(100, &d);
        d
    }

    #[test]
    fn a_flipped_bit_fails_the_toyota_checksum() {
        let dbc = dbc();
        let m = &dbc.messages()[0];
        let mut c = MessageCheck::for_message(m, Some(ChecksumKind::Toyota)).expect("checks");
        assert!(c.has_checksum() && c.has_counter());
        let d = frame(1234, 0);
        assert_eq!(c.check(m, 0.0, 100, false, &Payload::new(&d)), Ok(()));
        for bit in 0..56 {
            let mut bad = frame(1234, 1 + bit as u8);
            bad[bit / 8] ^= 1 << (bit % 8);
            let mut c = MessageCheck::for_message(m, Some(ChecksumKind::Toyota)).expect("checks");
            assert_eq!(
                c.check(m, 0.0, 100, false, &Payload::new(&bad)),
                Err(CheckFailure::Checksum),
                "bit {bit}"
            );
        }
    }

    #[test]
    fn counters_tolerate_lost_frames_and_refuse_an_interleaved_stream() {
        let dbc = dbc();
        let m = &dbc.messages()[0];
        let mut c = MessageCheck::for_message(m, None).expect("counter");
        assert!(!c.has_checksum());
        // Every 10th frame lost: 1 jump per 9 good steps, never dropped.
        let mut n = 0u8;
        for k in 0..300u32 {
            n = n.wrapping_add(1);
            if k % 10 == 0 {
                continue;
            }
            let t = f64::from(k) * 0.01;
            assert_eq!(
                c.check(m, t, 100, false, &Payload::new(&frame(0, n))),
                Ok(()),
                "frame {k}"
            );
        }
        assert_eq!(c.counter_jumps, 30 - 1);
        // Injected frames with their own counter between the real ones: every step breaks.
        let mut results = Vec::new();
        for k in 0..20u8 {
            n = n.wrapping_add(1);
            let t = 3.0 + f64::from(k) * 0.01;
            results.push(c.check(m, t, 100, false, &Payload::new(&frame(0, n))));
            results.push(c.check(
                m,
                t + 0.005,
                100,
                false,
                &Payload::new(&frame(0, k.wrapping_mul(37))),
            ));
        }
        // A second of silence: the counter starts over and the next frames pass again.
        assert_eq!(
            c.check(m, 4.5, 100, false, &Payload::new(&frame(0, 200))),
            Ok(())
        );
        assert_eq!(
            c.check(m, 4.51, 100, false, &Payload::new(&frame(0, 201))),
            Ok(())
        );
        let dropped = results.iter().filter(|r| r.is_err()).count();
        assert!(dropped >= 30, "{dropped} of {} dropped", results.len());
        // The first real frame continues the count; then every step breaks and the score
        // reaches MAX_BAD_COUNTER at the 6th frame.
        assert_eq!(results[..8].iter().filter(|r| r.is_err()).count(), 3);
    }

    #[test]
    fn dbc_names_choose_the_algorithm_like_opendbc() {
        let k = |n: &str| ChecksumKind::for_dbc(Path::new(n));
        assert_eq!(
            k("dbc/opendbc/toyota_rav4_2017_pt_generated.dbc"),
            Some(ChecksumKind::Toyota)
        );
        assert_eq!(k("toyota_adas.dbc"), Some(ChecksumKind::Toyota));
        assert_eq!(
            k("honda_civic_hatchback_ex_2017_can_generated.dbc"),
            Some(ChecksumKind::Honda)
        );
        assert_eq!(k("acura_ilx_2016_nidec.dbc"), Some(ChecksumKind::Honda));
        assert_eq!(k("hyundai_2015_ccan.dbc"), None);
        assert_eq!(k("reference_vehicle.dbc"), None);
    }
}
