//! The documentation's examples run: every fenced block marked `sh ci` or `console ci` in
//! README.md and docs/*.md. A `sh ci` block runs as one bash script (`-e -o pipefail`) and must
//! exit 0; in a `console ci` block every `$ ` line (with its `\` continuations) is a command that
//! must exit 0, and the lines after it, up to the next command, are its expected standard output:
//! line for line, where `...` alone on a line stands for any number of lines and `...` inside a
//! line for any text. Each page's blocks run in order in a fresh directory that holds
//! `examples/` (the repository's) and has `../shared` beside it, with this build's `nfc` first on
//! PATH, so a page can go on from what its previous block built.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// How a block is checked.
#[derive(Debug, PartialEq)]
enum Kind {
    Script,
    Console,
}

/// One marked block: where it is and what it says.
#[derive(Debug)]
struct Block {
    line: usize,
    kind: Kind,
    text: String,
}

/// The marked blocks of a Markdown page, in order.
fn blocks(markdown: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut open: Option<(usize, Option<Kind>, String)> = None;
    for (i, line) in markdown.lines().enumerate() {
        match &mut open {
            None => {
                if let Some(info) = line.strip_prefix("```") {
                    let kind = match info.trim() {
                        "sh ci" => Some(Kind::Script),
                        "console ci" => Some(Kind::Console),
                        _ => None,
                    };
                    open = Some((i + 1, kind, String::new()));
                }
            }
            Some((start, kind, text)) => {
                if line.starts_with("```") {
                    if let Some(kind) = kind.take() {
                        out.push(Block {
                            line: *start,
                            kind,
                            text: std::mem::take(text),
                        });
                    }
                    open = None;
                } else {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
    }
    out
}

/// A console block's commands, each with its expected output lines.
fn console_commands(text: &str) -> Vec<(String, Vec<String>)> {
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    let mut continued = false;
    for line in text.lines() {
        if continued {
            let (cmd, _) = out.last_mut().unwrap();
            cmd.push('\n');
            cmd.push_str(line);
            continued = line.ends_with('\\');
        } else if let Some(cmd) = line.strip_prefix("$ ") {
            out.push((cmd.to_string(), Vec::new()));
            continued = cmd.ends_with('\\');
        } else {
            let last = out.last_mut();
            let (_, expected) = last.expect("a console block starts with a `$ ` command");
            expected.push(line.to_string());
        }
    }
    out
}

/// Whether `actual` matches one expected line, where `...` stands for any text.
fn line_matches(expected: &str, actual: &str) -> bool {
    let parts: Vec<&str> = expected.split("...").collect();
    if parts.len() == 1 {
        return expected == actual;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !actual.starts_with(first) || actual.len() < first.len() + last.len() {
        return false;
    }
    let mut rest = &actual[first.len()..];
    for part in &parts[1..parts.len() - 1] {
        match rest.find(part) {
            Some(at) => rest = &rest[at + part.len()..],
            None => return false,
        }
    }
    rest.ends_with(last)
}

/// Whether the output lines match the expected ones, where a line `...` stands for any number
/// of lines.
fn output_matches(expected: &[String], actual: &[&str]) -> bool {
    match expected.split_first() {
        None => actual.is_empty(),
        Some((e, rest)) if e == "..." => {
            (0..=actual.len()).any(|skip| output_matches(rest, &actual[skip..]))
        }
        Some((e, rest)) => actual
            .split_first()
            .is_some_and(|(a, more)| line_matches(e, a) && output_matches(rest, more)),
    }
}

/// Runs one shell command in `dir`; its exit code, stdout and stderr.
fn shell(dir: &Path, script: &str) -> (i32, String, String) {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_nfc"));
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("bash")
        .args(["-e", "-o", "pipefail", "-c", script])
        .current_dir(dir)
        .env("PATH", path)
        .env("NO_COLOR", "1")
        .output()
        .expect("run bash");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// Runs one page's marked blocks; the failures, each naming the page and line.
fn run_page(page: &Path, shared: &Path) -> (usize, Vec<String>) {
    let root = common::root();
    let name = page.strip_prefix(&root).unwrap().display().to_string();
    let markdown = std::fs::read_to_string(page).unwrap();
    let blocks = blocks(&markdown);
    if blocks.is_empty() {
        return (0, Vec::new());
    }
    let base = common::temp_dir(&format!("docs-{}", name.replace('/', "-")));
    let dir = base.join("work");
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(root.join("examples"), dir.join("examples")).unwrap();
    std::os::unix::fs::symlink(shared, base.join("shared")).unwrap();
    let mut failures = Vec::new();
    for block in &blocks {
        let at = format!("{name}:{}", block.line);
        match block.kind {
            Kind::Script => {
                let (code, out, err) = shell(&dir, &block.text);
                if code != 0 {
                    failures.push(format!(
                        "{at}: exit {code}\n{}\nstdout:\n{out}\nstderr:\n{err}",
                        block.text
                    ));
                }
            }
            Kind::Console => {
                for (cmd, expected) in console_commands(&block.text) {
                    let (code, out, err) = shell(&dir, &cmd);
                    let actual: Vec<&str> = out.lines().map(str::trim_end).collect();
                    let expected: Vec<String> =
                        expected.iter().map(|l| l.trim_end().to_string()).collect();
                    if code != 0 {
                        failures.push(format!("{at}: `{cmd}` exit {code}\nstderr:\n{err}"));
                    } else if !output_matches(&expected, &actual) {
                        failures.push(format!(
                            "{at}: `{cmd}` printed\n{out}\nwhere the page says\n{}",
                            expected.join("\n")
                        ));
                    }
                }
            }
        }
    }
    (blocks.len(), failures)
}

/// The pages whose blocks run: the README and every page of the user guide.
fn pages() -> Vec<PathBuf> {
    let root = common::root();
    let mut pages = vec![root.join("README.md")];
    let mut guide: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    guide.sort();
    pages.extend(guide);
    pages
}

#[test]
fn every_marked_example_in_the_readme_and_the_guide_runs() {
    let Some(shared) = common::shared() else {
        return;
    };
    // The examples include `verify --backend gap8` and `rv32`, which need the cross compiler.
    if !common::rv32_tools() {
        return;
    }
    // The pages are independent (each its own directory), so they run at once.
    let results: Vec<(usize, Vec<String>)> = std::thread::scope(|s| {
        let runs: Vec<_> = pages()
            .into_iter()
            .map(|page| {
                let shared = &shared;
                s.spawn(move || run_page(&page, shared))
            })
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let ran: usize = results.iter().map(|r| r.0).sum();
    let failures: Vec<String> = results.into_iter().flat_map(|r| r.1).collect();
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
    // The README's own example and the guide's command pages must be among them.
    assert!(ran >= 5, "only {ran} marked blocks found");
}

#[test]
fn the_readme_shows_how_to_compile_your_own_model_in_a_marked_block() {
    let root = common::root();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let marked = blocks(&readme);
    assert!(
        marked.iter().any(|b| b.text.contains("nfc compile")),
        "README.md has no `sh ci` block that runs `nfc compile`"
    );
    assert!(
        readme.lines().count() <= 150,
        "README.md has {} lines; it should stay at most 150 (the rest goes under docs/)",
        readme.lines().count()
    );
}

#[test]
fn a_console_block_compares_its_output() {
    let page =
        "text\n```console ci\n$ echo a; \\\n  echo b\na\n...\n$ echo 'x 12 y'\nx ... y\n```\n";
    let b = blocks(page);
    assert_eq!(b.len(), 1);
    assert_eq!(b[0].kind, Kind::Console);
    let cmds = console_commands(&b[0].text);
    assert_eq!(cmds.len(), 2);
    assert_eq!(cmds[0].0, "echo a; \\\n  echo b");
    assert!(output_matches(&cmds[0].1, &["a", "b"]));
    assert!(!output_matches(&cmds[0].1, &["b", "a"]));
    assert!(output_matches(&cmds[1].1, &["x 12 y"]));
    assert!(!output_matches(&cmds[1].1, &["x 12 z"]));
    assert!(!output_matches(&cmds[1].1, &["x 12 y", "more"]));
    // Unmarked blocks do not run.
    assert!(blocks("```sh\nfalse\n```\n```text\n$ false\n```\n").is_empty());
}
