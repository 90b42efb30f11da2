//! Launch files with `--set` assignments (`platoon run|launch FILE --set ...`).
#![no_main]

#[path = "../checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|bytes: &[u8]| checks::check_launch_file(bytes));
