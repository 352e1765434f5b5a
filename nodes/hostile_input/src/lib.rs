//! Seeded property tests of decoders and parsers against hostile input (see the README).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// Cases per target by default: 100 000 in an optimised build (CI runs `cargo test --release`), a twentieth
/// of that in a debug build.
pub const DEFAULT_CASES: u32 = if cfg!(debug_assertions) {
    5_000
} else {
    100_000
};

/// Cases per target: `HEAD_PROPERTY_CASES`, else [`DEFAULT_CASES`].
pub fn cases() -> u32 {
    std::env::var("HEAD_PROPERTY_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES)
}

/// A deterministic runner for `target`: its seed mixes the target's name with `HEAD_PROPERTY_SEED`.
pub fn runner(target: &str, cases: u32) -> TestRunner {
    let seed: u64 = std::env::var("HEAD_PROPERTY_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(19);
    // FNV-1a of the name, so each target draws its own cases.
    let name_hash = target.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    });
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&name_hash.to_le_bytes());
    key[8..16].copy_from_slice(&seed.to_le_bytes());
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &key))
}

/// One way to damage an input.
#[derive(Debug, Clone)]
pub enum Damage {
    Flip {
        at: usize,
        mask: u8,
    },
    /// A length field (`width` bytes, little endian) overwritten at an offset aligned to `width`.
    Length {
        at: usize,
        value: u64,
    },
    Cut {
        at: usize,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    Append(Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    let lengths = prop_oneof![
        Just(u64::MAX),
        Just(u64::from(u32::MAX)),
        Just(0x7fff_ffff),
        Just(1 << 40),
        Just(1 << 30),
        Just(1 << 20),
        Just(4096),
        Just(0),
        any::<u64>()
    ];
    prop_oneof![
        3 => (any::<usize>(), 1u8..=255).prop_map(|(at, mask)| Damage::Flip { at, mask }),
        3 => (any::<usize>(), lengths).prop_map(|(at, value)| Damage::Length { at, value }),
        1 => any::<usize>().prop_map(|at| Damage::Cut { at }),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Damage::Insert { at, bytes }),
        1 => proptest::collection::vec(any::<u8>(), 1..64).prop_map(Damage::Append),
    ]
}

/// `valid` with each damage applied in turn; `length_width` is the size of the format's length fields.
pub fn apply(mut bytes: Vec<u8>, damages: &[Damage], length_width: usize) -> Vec<u8> {
    for d in damages {
        let n = bytes.len();
        match d {
            Damage::Flip { at, mask } if n > 0 => bytes[at % n] ^= mask,
            Damage::Length { at, value } if n >= length_width => {
                let o = length_width * (at % (n / length_width));
                let le = value.to_le_bytes();
                bytes[o..o + length_width].copy_from_slice(&le[..length_width]);
            }
            Damage::Cut { at } => bytes.truncate(at % (n + 1)),
            Damage::Insert { at, bytes: b } => {
                let at = at % (n + 1);
                bytes.splice(at..at, b.iter().copied());
            }
            Damage::Append(tail) => bytes.extend_from_slice(tail),
            _ => {}
        }
    }
    bytes
}

/// Damaged copies of `valid`: one to five damages each.
pub fn damaged(valid: Vec<u8>, length_width: usize) -> impl Strategy<Value = Vec<u8>> {
    assert!(
        (1..=8).contains(&length_width),
        "length fields are 1 to 8 bytes"
    );
    proptest::collection::vec(damage(), 1..6)
        .prop_map(move |d| apply(valid.clone(), &d, length_width))
}

/// A text parser as a target: `cases()` damaged copies of `valid` (bytes flipped, pieces cut or inserted,
/// then read as UTF-8 with replacement) go through `parse`, which must not panic, and may hold at most
/// `bound_bytes(text length)` while it runs. Panics with the first failing case, shrunk.
pub fn check_text_parser<R>(
    target: &str,
    valid: &str,
    parse: impl Fn(&str) -> R,
    bound_bytes: impl Fn(usize) -> usize,
) {
    let mut runner = runner(target, cases());
    runner
        .run(&damaged(valid.as_bytes().to_vec(), 1), |bytes| {
            let text = String::from_utf8_lossy(&bytes);
            let (_, peak) = metered(|| parse(&text));
            let bound = bound_bytes(text.len());
            prop_assert!(
                peak <= bound,
                "{} bytes held {peak} (bound {bound})",
                text.len()
            );
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{target}: {e}"));
}

/// Counts the bytes the current thread holds (install with `#[global_allocator]` in a test binary).
pub struct MeteredAllocator;

thread_local! {
    static HELD: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for MeteredAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded unchanged to the system allocator.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let _ = HELD.try_with(|h| {
                let now = h.get() + layout.size();
                h.set(now);
                let _ = PEAK.try_with(|m| m.set(m.get().max(now)));
            });
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) };
        let _ = HELD.try_with(|h| h.set(h.get().saturating_sub(layout.size())));
    }
}

/// Runs `f`; returns its result and the most bytes this thread held beyond what it held before
/// (0 unless the test binary installed [`MeteredAllocator`]). A block freed by another thread is not
/// subtracted here, so the figure errs high, never low.
pub fn metered<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let base = HELD.with(|h| h.get());
    PEAK.with(|m| m.set(base));
    let r = f();
    (r, PEAK.with(|m| m.get()).saturating_sub(base))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::strategy::ValueTree;

    #[test]
    fn a_length_damage_writes_an_aligned_little_endian_field() {
        let out = apply(
            vec![0; 12],
            &[Damage::Length {
                at: 5,
                value: 0x0102_0304,
            }],
            4,
        );
        // 5 % 3 slots = slot 2: bytes 8..12.
        assert_eq!(out, [0, 0, 0, 0, 0, 0, 0, 0, 4, 3, 2, 1]);
    }

    #[test]
    fn the_same_target_draws_the_same_cases() {
        let draw = |target: &str| {
            let mut r = runner(target, 1);
            damaged(vec![1, 2, 3, 4, 5, 6, 7, 8], 4)
                .new_tree(&mut r)
                .unwrap()
                .current()
        };
        assert_eq!(draw("a"), draw("a"));
        assert_ne!(draw("a"), draw("b"));
    }
}
