//! Payloads off the bus, as every node decodes them.
#![no_main]

#[path = "../checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|bytes: &[u8]| checks::check_bus_message(bytes));
