//! The seeded mutator: a stable-toolchain stand-in for a coverage-guided fuzzer. Each input
//! is a seed of the target's corpus with one to [`MAX_MUTATIONS`] random edits, all drawn
//! from one `ChaCha8Rng`, so `--seed S` replays a run exactly.

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;

/// Most edits stacked on one input.
pub const MAX_MUTATIONS: usize = 8;
/// Longest input produced, bytes (inputs grow by insertion and duplication).
pub const MAX_INPUT_BYTES: usize = 1 << 20;
/// Longest run inserted, duplicated or deleted at once, bytes.
const MAX_RUN: usize = 64;

/// Bytes that often sit on a boundary.
const INTERESTING_BYTES: [u8; 10] = [0, 1, 0x7f, 0x80, 0xff, b'\n', b'\r', b' ', b'{', b'"'];

/// Numbers that often sit on a boundary, for text formats (counts, sizes, coordinates).
const INTERESTING_NUMBERS: [&str; 14] = [
    "0",
    "-1",
    "1",
    "255",
    "65536",
    "2147483647",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "99999999999999999999999",
    "1e308",
    "-1e308",
    "nan",
    "inf",
];

/// Little-endian integers that often sit on a boundary, for binary formats.
const INTERESTING_WORDS: [u32; 8] =
    [0, 1, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff, 0xffff, 0x1_0000, 0x7f80_0000];

/// Replaces one run of ASCII digits in `input` by an interesting number.
fn swap_number(rng: &mut ChaCha8Rng, input: &mut Vec<u8>) {
    let starts: Vec<usize> = (0..input.len())
        .filter(|&i| input[i].is_ascii_digit() && (i == 0 || !input[i - 1].is_ascii_digit()))
        .collect();
    if starts.is_empty() {
        return;
    }
    let start = starts[rng.random_range(0..starts.len())];
    let end = (start..input.len()).find(|&i| !input[i].is_ascii_digit()).unwrap_or(input.len());
    let with = INTERESTING_NUMBERS[rng.random_range(0..INTERESTING_NUMBERS.len())];
    input.splice(start..end, with.bytes());
}

/// One random edit.
fn mutate_once(rng: &mut ChaCha8Rng, input: &mut Vec<u8>, corpus: &[Vec<u8>]) {
    let len = input.len();
    match rng.random_range(0..9) {
        0 if len > 0 => {
            let i = rng.random_range(0..len);
            input[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = rng.random_range(0..len);
            input[i] = INTERESTING_BYTES[rng.random_range(0..INTERESTING_BYTES.len())];
        }
        2 => {
            let at = rng.random_range(0..=len);
            let n = rng.random_range(1..=MAX_RUN);
            let mut run = vec![0u8; n];
            rng.fill_bytes(&mut run);
            input.splice(at..at, run);
        }
        3 if len > 0 => {
            let at = rng.random_range(0..len);
            let n = rng.random_range(1..=MAX_RUN).min(len - at);
            input.drain(at..at + n);
        }
        4 if len > 0 => {
            let at = rng.random_range(0..len);
            let n = rng.random_range(1..=MAX_RUN).min(len - at);
            let run = input[at..at + n].to_vec();
            let to = rng.random_range(0..=len);
            input.splice(to..to, run);
        }
        5 if len >= 4 => {
            let at = rng.random_range(0..=len - 4);
            let w = INTERESTING_WORDS[rng.random_range(0..INTERESTING_WORDS.len())];
            input[at..at + 4].copy_from_slice(&w.to_le_bytes());
        }
        6 => swap_number(rng, input),
        7 if !corpus.is_empty() => {
            // Splice: this input's head with another seed's tail.
            let other = &corpus[rng.random_range(0..corpus.len())];
            let cut = rng.random_range(0..=len);
            let from = rng.random_range(0..=other.len());
            input.truncate(cut);
            input.extend_from_slice(&other[from..]);
        }
        8 if len > 0 => {
            let keep = rng.random_range(0..len);
            input.truncate(keep);
        }
        _ => {}
    }
    input.truncate(MAX_INPUT_BYTES);
}

/// The next input: a random seed of `corpus`, mutated.
pub fn next_input(rng: &mut ChaCha8Rng, corpus: &[Vec<u8>]) -> Vec<u8> {
    let mut input = if corpus.is_empty() {
        Vec::new()
    } else {
        corpus[rng.random_range(0..corpus.len())].clone()
    };
    // Now and then a seed unchanged, to check the happy path stays happy.
    let edits = rng.random_range(0..=MAX_MUTATIONS);
    for _ in 0..edits {
        mutate_once(rng, &mut input, corpus);
    }
    input
}
