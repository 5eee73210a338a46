//! The `nfc` binary: all logic lives in the library's `cli` module.

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so a reader that closes the pipe early (`nfc sim ELF | grep -q PASS`,
    // `nfc inspect M | head`) made every later print panic; with the default action nfc ends
    // there quietly, as other Unix tools do.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_DFL before any thread starts has no
    // preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    nfc::cli::main()
}
