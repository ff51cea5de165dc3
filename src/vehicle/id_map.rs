//! Hash maps keyed by a CAN id, `(id, extended)`, or another small integer (a radar slot),
//! with a multiplicative hash instead of the standard library's SipHash.
//!
//! The decoder looks up every frame's id in its route and check tables (three lookups per
//! frame); with SipHash, whose DoS resistance buys nothing for keys that are 29-bit ids of
//! the vehicle's own DBC, hashing was ≈ 5 % of a replay. One multiplication by a 64-bit odd
//! constant (Fibonacci hashing, the top bits carry the mix) spreads consecutive ids across
//! hashbrown's buckets. Nothing iterates these maps in an order that reaches an output.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// `(id, extended)` → `V`.
pub(super) type IdMap<V> = FastMap<(u32, bool), V>;

/// Small integer keys (CAN ids, radar slots) → `V`.
pub(super) type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<IdHasher>>;

/// Folds the written integers into one word and multiplies it by 2⁶⁴/φ.
#[derive(Default)]
pub(super) struct IdHasher(u64);

impl Hasher for IdHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u8(b);
        }
    }

    fn write_u8(&mut self, i: u8) {
        self.0 = (self.0.rotate_left(8) ^ u64::from(i)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }

    fn write_u16(&mut self, i: u16) {
        self.write_u32(u32::from(i));
    }

    fn write_u32(&mut self, i: u32) {
        self.0 = (self.0.rotate_left(32) ^ u64::from(i)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_and_extended_ids_stay_apart() {
        let mut m: IdMap<u32> = IdMap::default();
        for id in 0..0x800u32 {
            m.insert((id, false), id);
            m.insert((id, true), id + 0x1000);
        }
        assert_eq!(m.len(), 0x1000);
        assert_eq!(m.get(&(0x7ff, false)), Some(&0x7ff));
        assert_eq!(m.get(&(0x7ff, true)), Some(&0x17ff));
        assert_eq!(m.get(&(0x800, false)), None);
    }
}
