//! The GAP8 cluster simulator on arbitrary bytes: loading an ELF and running what loads for a few
//! thousand cycles must give a result or an error, never a panic, a hang or an unbounded
//! allocation. `cargo fuzz run elf`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(mut m) = gap8_sim::Machine::load("fuzz.elf", data) {
        let _ = m.run(20_000);
    }
});
