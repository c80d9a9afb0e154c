//! `tools` flags: wrong values are named with what is allowed.

use std::process::Command;

fn tools(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tools"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_values_are_named() {
    let (code, err) = tools(&["jitter", "--duration=0"]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("--duration") && err.contains("greater than 0"),
        "{err}"
    );
    let (code, err) = tools(&["bench", "ipc", "--samples", "0"]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("--samples") && err.contains("at least 1"),
        "{err}"
    );
    let (code, err) = tools(&["launch", "--mode", "fast"]);
    assert_ne!(code, Some(0));
    assert!(err.contains("fast") && err.contains("realtime"), "{err}");
}
