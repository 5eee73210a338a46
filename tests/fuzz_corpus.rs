//! Replays the importer fuzz corpus (fuzz/corpus/import) and the inputs that once crashed it
//! (fuzz/regressions) as a regular test: each must import to a graph or give an error, and an
//! imported graph must survive the passes and a run of the float interpreter, without panicking.

mod common;

#[test]
fn fuzz_corpus_never_panics() {
    let mut n = 0;
    for dir in ["fuzz/corpus/import", "fuzz/regressions"] {
        let mut files: Vec<_> = std::fs::read_dir(common::root().join(dir))
            .expect(dir)
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for f in files {
            let bytes = std::fs::read(&f).unwrap();
            let result = std::panic::catch_unwind(|| {
                if let Ok(g) = nfc::onnx::import_bytes(&bytes, "corpus", &Default::default()) {
                    common::canonicalize_and_run_small(g);
                }
            });
            assert!(result.is_ok(), "{} panicked", f.display());
            n += 1;
        }
    }
    assert!(n > 100, "only {n} corpus files");
    eprintln!("{n} corpus files replayed");
}
