//! Parse + check + derive + print on arbitrary bytes: must never panic, overflow or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (src, bad) = ocp::decode(data);
    if bad.is_some() {
        return;
    }
    let (compiled, diags) = ocp::compile(&src);
    let _ = ocp::diagnostic::render(&diags, "fuzz.ocp", &src);
    if let Some(c) = compiled {
        let _ = ocp::diagnostic::render(c.derivation_diagnostics(), "fuzz.ocp", &src);
        let _ = ocp::output::text(&c);
        let _ = ocp::output::latex(&c);
        let _ = ocp::output::json(&c);
    }
});
