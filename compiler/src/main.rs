//! The `nfc` binary: all logic lives in the library's `cli` module.

fn main() -> std::process::ExitCode {
    nfc::cli::main()
}
