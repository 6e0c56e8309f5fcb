//! `glint-fuzz`: a seeded mutation fuzzer for every parser glint exposes to outside bytes
//! (issue #16 "Also"; nightly and cargo-fuzz are not available, so no coverage feedback: a
//! deterministic stream of mutated seeds instead). Each input must parse or fail without a
//! panic and without an allocation far beyond its size; the first violation is written to
//! the crash folder with the seed that reproduces it, and the run fails.
//!
//! ```text
//! glint-fuzz [--target NAME|all] [--seconds N] [--seed S] [--crash-dir DIR] [--list]
//! ```
//!
//! The documented long run (README "Fuzzing") is 600 s per target; CI runs a few seconds per
//! target through the integration test `fuzz::seeded_run_finds_nothing`. Built only with
//! feature `test-support` (on for `cargo test`).

mod alloc;
mod mutate;
mod targets;

use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use alloc::{Counting, Usage};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Default time per target, seconds (the documented long run).
const DEFAULT_SECONDS: f64 = 600.0;
/// Allowed allocation above the baseline for one input: this much, plus
/// [`ALLOC_PER_INPUT_BYTE`] per input byte (a parser may copy its input a few times over).
const ALLOC_BASE_BYTES: u64 = 64 << 20;
/// Allowed allocation per input byte.
const ALLOC_PER_INPUT_BYTE: u64 = 64;

struct Options {
    target: String,
    seconds: f64,
    seed: u64,
    crash_dir: PathBuf,
    list: bool,
}

fn parse_args() -> Result<Options, String> {
    let mut o = Options {
        target: "all".into(),
        seconds: DEFAULT_SECONDS,
        seed: 0,
        crash_dir: PathBuf::from("target/fuzz-crashes"),
        list: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--target" => o.target = value()?,
            "--seconds" => o.seconds = value()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--seed" => o.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--crash-dir" => o.crash_dir = PathBuf::from(value()?),
            "--list" => o.list = true,
            other => return Err(format!("unknown argument {other:?} (see the file's docs)")),
        }
    }
    Ok(o)
}

/// One target's run.
struct Report {
    inputs: u64,
    elapsed: Duration,
    max_alloc: u64,
    max_peak: u64,
}

/// Fuzzes `target` for `seconds`; `Err` with a description of the first failure.
fn run(target: &targets::Target, o: &Options) -> Result<Report, String> {
    let corpus = (target.corpus)();
    let mut runner = (target.make)()?;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let started = Instant::now();
    let budget = Duration::from_secs_f64(o.seconds.max(0.0));
    let mut report = Report { inputs: 0, elapsed: Duration::ZERO, max_alloc: 0, max_peak: 0 };
    while started.elapsed() < budget {
        let input = mutate::next_input(&mut rng, &corpus);
        let limit = ALLOC_BASE_BYTES + ALLOC_PER_INPUT_BYTE * input.len() as u64;
        let before = Usage::start();
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| runner(&input)));
        let used = before.finish();
        report.inputs += 1;
        report.max_alloc = report.max_alloc.max(used.largest);
        report.max_peak = report.max_peak.max(used.peak);
        let problem = match outcome {
            Err(_) => Some("panicked".to_string()),
            Ok(()) if used.peak > limit => {
                Some(format!("allocated {} bytes for a {}-byte input", used.peak, input.len()))
            }
            Ok(()) => None,
        };
        if let Some(problem) = problem {
            let file = o
                .crash_dir
                .join(format!("{}-seed{}-input{}.bin", target.name, o.seed, report.inputs));
            let saved =
                std::fs::create_dir_all(&o.crash_dir).and_then(|()| std::fs::write(&file, &input));
            let saved = match saved {
                Ok(()) => format!("input saved to {}", file.display()),
                Err(e) => format!("input not saved: {e}"),
            };
            return Err(format!("{}: input {} {problem}; {saved}", target.name, report.inputs));
        }
    }
    report.elapsed = started.elapsed();
    Ok(report)
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / f64::from(1u32 << 20)
}

fn main() -> ExitCode {
    let o = match parse_args() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("glint-fuzz: {e}");
            return ExitCode::FAILURE;
        }
    };
    let all = targets::all();
    if o.list {
        for t in &all {
            println!("{:14} {}", t.name, t.what);
        }
        return ExitCode::SUCCESS;
    }
    let chosen: Vec<&targets::Target> =
        all.iter().filter(|t| o.target == "all" || o.target == t.name).collect();
    if chosen.is_empty() {
        eprintln!("glint-fuzz: no target {:?} (see --list)", o.target);
        return ExitCode::FAILURE;
    }
    // A panic is reported by the harness with its input; the hook adds where it happened.
    for t in chosen {
        match run(t, &o) {
            Ok(r) => println!(
                "{:14} {:>10} inputs in {:>6.1} s ({:>8.0}/s), no panic, largest allocation {:.2} MiB, peak {:.2} MiB (seed {})",
                t.name,
                r.inputs,
                r.elapsed.as_secs_f64(),
                r.inputs as f64 / r.elapsed.as_secs_f64().max(1e-9),
                mib(r.max_alloc),
                mib(r.max_peak),
                o.seed
            ),
            Err(e) => {
                eprintln!("glint-fuzz: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
