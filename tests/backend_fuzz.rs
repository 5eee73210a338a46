//! The back end's differential fuzzer, deterministic: random small CNNs over every operator
//! family (see `tests/fuzzgen`), each compiled with random budgets and checked with
//! `nfc verify --layers` (every layer of the host C bit for bit against the integer
//! interpreter). A proptest with a fixed seed, so CI runs the same cases every time; the
//! cargo-fuzz target `fuzz/fuzz_targets/backend.rs` explores beyond them.

mod common;
mod fuzzgen;

use std::path::Path;

use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// Runs `cases` generated cases from proptest's deterministic generator `stream`; fails with
/// every case that showed a bug (its seed, its operators, what went wrong).
fn fuzz(stream: u8, cases: u32) {
    let root = common::temp_dir(&format!("backend-fuzz-{stream}"));
    // NFC_FUZZ_BIN runs the same cases against another nfc build (an older commit, say)
    let bin = std::env::var_os("NFC_FUZZ_BIN").map(std::path::PathBuf::from);
    let nfc = bin
        .as_deref()
        .unwrap_or(Path::new(env!("CARGO_BIN_EXE_nfc")));
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(
        config,
        TestRng::from_seed(RngAlgorithm::ChaCha, &[stream; 32]),
    );
    // [bit-exact, rejected, bit-exact with a zero-point tensor]
    let counts = std::cell::RefCell::new([0usize; 3]);
    let bugs = std::cell::RefCell::new(Vec::<String>::new());
    let start = std::time::Instant::now();
    let result = runner.run(&proptest::num::u64::ANY, |seed| {
        let case = fuzzgen::generate(seed);
        let dir = fuzzgen::case_dir(&root, seed);
        match fuzzgen::check(nfc, &case, &dir, seed) {
            fuzzgen::Outcome::Exact => {
                counts.borrow_mut()[0] += 1;
                let json = std::fs::read_to_string(dir.join("build/model.nfc.json"));
                if json.is_ok_and(|j| j.contains("\"zero_point\"")) {
                    counts.borrow_mut()[2] += 1;
                }
                let _ = std::fs::remove_dir_all(&dir);
            }
            fuzzgen::Outcome::Rejected(why) => {
                if std::env::var_os("NFC_FUZZ_SHOW_REJECTED").is_some() {
                    eprintln!("seed {seed} rejected: {}", why.trim());
                }
                counts.borrow_mut()[1] += 1;
                let _ = std::fs::remove_dir_all(&dir);
            }
            fuzzgen::Outcome::Bug(what) => bugs.borrow_mut().push(format!(
                "seed {seed} ({}; {}):\n{what}",
                case.ops.join(" -> "),
                case.flags.join(" ")
            )),
        }
        // keep going: report every bug of the run at once, not the first one shrunk
        Ok(())
    });
    let [exact, rejected, with_zero_point] = *counts.borrow();
    eprintln!(
        "backend fuzz stream {stream}: {cases} graphs in {:.1} s: {exact} bit-exact ({with_zero_point} with a zero-point tensor), {rejected} rejected with a user-facing error, {} bugs",
        start.elapsed().as_secs_f64(),
        bugs.borrow().len()
    );
    result.expect("fuzz run");
    let bugs = bugs.borrow();
    assert!(
        bugs.is_empty(),
        "{} bugs:\n{}",
        bugs.len(),
        bugs.join("\n\n")
    );
    // the zero points' readers (padded convolutions, pools, Mul) stay covered: LeakyRelu outputs
    // are one-sided
    assert!(
        with_zero_point * 10 >= exact,
        "only {with_zero_point} of {exact} bit-exact cases had a zero point"
    );
    // the generator stays useful: most cases must get all the way through verify
    assert!(
        exact * 10 >= cases as usize * 7,
        "only {exact} of {cases} cases compiled; the generator makes too many graphs nfc rejects"
    );
}

#[test]
fn random_graphs_bit_exact_a() {
    fuzz(1, 150);
}

#[test]
fn random_graphs_bit_exact_b() {
    fuzz(2, 150);
}

/// More cases than CI runs, from another stream: `NFC_FUZZ_STREAM=3 NFC_FUZZ_CASES=1000 cargo
/// test --release --test backend_fuzz -- --ignored explore` (defaults: stream 3, 300 cases).
#[test]
#[ignore = "long: explores beyond CI's cases"]
fn explore() {
    let var = |name: &str, default: u32| {
        std::env::var(name)
            .ok()
            .map(|v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("{name}={v}: not a number"))
            })
            .unwrap_or(default)
    };
    let stream = var("NFC_FUZZ_STREAM", 3);
    let stream =
        u8::try_from(stream).unwrap_or_else(|_| panic!("NFC_FUZZ_STREAM={stream}: 0 to 255"));
    fuzz(stream, var("NFC_FUZZ_CASES", 300));
}

/// The cases in which the fuzzer found each class of wrong code before it was fixed, run on
/// every CI run by name: a Mul of two `[1, C, 1, 1]` vectors (the C computed `a * a`), a
/// broadcast operand first (schedule replay failure), a concat of a graph input and a computed
/// tensor (the computed slice had no home and was never stored), and a constant first operand
/// of the output's shape (never loaded).
#[test]
fn seeds_that_found_bugs() {
    let root = common::temp_dir("backend-fuzz-seeds");
    let nfc = Path::new(env!("CARGO_BIN_EXE_nfc"));
    for seed in [
        10919147212367062217u64,
        4601183587367074916,
        2714927341114686731,
        12059657394170523765,
        18433030489662218671,
    ] {
        let case = fuzzgen::generate_before_transposed(seed);
        let outcome = fuzzgen::check(nfc, &case, &fuzzgen::case_dir(&root, seed), seed);
        assert_eq!(
            outcome,
            fuzzgen::Outcome::Exact,
            "seed {seed}: {}",
            case.ops.join(" -> ")
        );
    }
}

/// The cases of the current generator (concats of earlier values) whose graph output
/// concatenates a tensor placed elsewhere: one tensor twice (it once stopped `nfc compile` with an
/// internal error, then with a user-facing refusal), a tensor another concat reads too, the graph
/// input itself. The quantizer gives such an output a copy of the input; each compiles and is
/// bit-exact, and the copy is in the build.
#[test]
fn graph_outputs_that_concatenate_tensors_placed_elsewhere_get_copies() {
    let root = common::temp_dir("backend-fuzz-shared");
    let nfc = Path::new(env!("CARGO_BIN_EXE_nfc"));
    for seed in [
        863521432157010429u64,
        14139124194313720929,
        17012879172650565483,
        14085838123596377174,
        10488734419455801816,
    ] {
        let case = fuzzgen::generate_before_fixed_range_concats(seed);
        let dir = fuzzgen::case_dir(&root, seed);
        let outcome = fuzzgen::check(nfc, &case, &dir, seed);
        assert_eq!(
            outcome,
            fuzzgen::Outcome::Exact,
            "seed {seed}: {}",
            case.ops.join(" -> ")
        );
        let json = std::fs::read_to_string(dir.join("build/model.nfc.json")).unwrap();
        assert!(
            json.contains("_copy\""),
            "seed {seed}: no copy in the build"
        );
    }
}
