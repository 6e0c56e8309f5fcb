//! FNV-1a 64-bit hashing (Fowler–Noll–Vo, the `FNV-1a` variant, 64-bit offset basis and
//! prime): the one stable, non-cryptographic hash of the crate. It keys the LINE-2D template
//! cache and checksums every blob the store writes, so its values must never change (both are
//! persisted); unlike `std`'s `DefaultHasher` it is the same on every platform and Rust
//! version. Multi-byte values are fed little-endian.

/// FNV-1a 64-bit offset basis.
pub const FNV1A64_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64-bit prime.
pub const FNV1A64_PRIME: u64 = 0x0000_0100_0000_01b3;

/// An incremental FNV-1a 64-bit hasher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Self(FNV1A64_OFFSET)
    }
}

impl Fnv1a64 {
    /// Feeds bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(FNV1A64_PRIME);
        }
    }

    /// Feeds an `f64`'s bit pattern (little-endian).
    pub fn f64(&mut self, v: f64) {
        self.write(&v.to_bits().to_le_bytes());
    }

    /// Feeds a `u64` (little-endian).
    pub fn u64(&mut self, v: u64) {
        self.write(&v.to_le_bytes());
    }

    /// The hash of everything fed so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// FNV-1a 64-bit hash of `bytes` in one call.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a64::default();
    h.write(bytes);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_test_vectors() {
        // FNV-1a 64 reference values (Fowler/Noll/Vo test suite).
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn incremental_equals_one_shot_and_values_are_little_endian() {
        let mut h = Fnv1a64::default();
        h.write(b"foo");
        h.write(b"bar");
        assert_eq!(h.finish(), fnv1a64(b"foobar"));
        let mut h = Fnv1a64::default();
        h.u64(0x0102_0304_0506_0708);
        assert_eq!(h.finish(), fnv1a64(&[8, 7, 6, 5, 4, 3, 2, 1]));
        let mut h = Fnv1a64::default();
        h.f64(1.5);
        assert_eq!(h.finish(), fnv1a64(&1.5f64.to_bits().to_le_bytes()));
    }
}
