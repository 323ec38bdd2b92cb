//! The REPL through a real pseudo-terminal: prompt, tab completion, history (up arrow, and
//! saved between sessions).

use std::process::Command;

#[test]
fn typing_with_completion_and_history() {
    let home = std::env::temp_dir().join(format!("ocp-pty-{}", std::process::id()));
    std::fs::create_dir_all(&home).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ocp"));
    cmd.args(["repl", "examples/double_integrator.ocp"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("HOME", &home);
    let mut p = rexpect::session::spawn_command(cmd, Some(20_000)).unwrap();
    p.exp_string("ocp> ").unwrap();
    // `:cost` + Tab completes to `:costates`.
    p.send(":cost").unwrap();
    p.send("\t").unwrap();
    p.send_line("").unwrap();
    p.exp_string("Costate equations").unwrap();
    p.exp_string("p_x2' = -dH/dx2 = -p_x1").unwrap();
    p.exp_string("ocp> ").unwrap();
    // A name in scope completes too: `alp` + Tab → `alpha`.
    p.send("2*alp").unwrap();
    p.send("\t").unwrap();
    p.send_line("").unwrap();
    p.exp_string("2*alpha = 2").unwrap();
    p.exp_string("ocp> ").unwrap();
    // Up arrow twice recalls `:costates`.
    p.send("\x1b[A\x1b[A").unwrap();
    p.send_line("").unwrap();
    p.exp_string("Costate equations").unwrap();
    p.exp_string("ocp> ").unwrap();
    p.send_line(":quit").unwrap();
    p.exp_eof().unwrap();
    let history = std::fs::read_to_string(home.join(".ocp_history")).unwrap();
    assert!(history.contains(":costates") && history.contains("2*alpha"), "{history}");
    std::fs::remove_dir_all(&home).ok();
}
