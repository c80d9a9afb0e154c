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

/// `tools <args>` run from the repository root (where the experiments'
/// default configuration paths point): exit code, stdout, stderr.
fn tools_at_root(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tools"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_experiment_takes_the_same_output_and_config_flags() {
    for exp in ["subcount", "ffmpc", "contour"] {
        let (code, help, _) = tools_at_root(&["experiment", exp, "--help"]);
        assert_eq!(code, Some(0), "{exp}");
        for flag in [
            "--json <FILE>",
            "--plots <DIR>",
            "--quick",
            "--controller <FILE>",
            "--plant <FILE>",
        ] {
            assert!(help.contains(flag), "{exp} --help lacks {flag}:\n{help}");
        }
        // The old spellings still parse but are not advertised.
        assert!(
            !help.contains("--short") && !help.contains("--config"),
            "{exp} --help:\n{help}"
        );
    }
    // The short help lists an enum flag's values in one bracket.
    let (_, help, _) = tools_at_root(&["experiment", "contour", "-h"]);
    assert!(help.contains("[possible values: qp, clarabel]"), "{help}");
    assert!(
        help.contains("[possible values: runs, fmax, horizon, table41]"),
        "{help}"
    );
}

#[test]
fn the_old_spellings_short_and_config_still_parse() {
    // A controller file that does not exist: the run stops at reading it,
    // which shows the flag was taken (clap would refuse an unknown one).
    let missing = "/nonexistent/controller.toml";
    for exp in ["subcount", "ffmpc", "contour"] {
        for (quick, config) in [("--short", "--config"), ("--quick", "--controller")] {
            let (code, _, err) = tools_at_root(&["experiment", exp, quick, config, missing]);
            assert_eq!(code, Some(1), "{exp} {quick} {config}: {err}");
            assert!(
                err.contains(missing) && !err.contains("unexpected argument"),
                "{exp} {quick} {config}: {err}"
            );
        }
    }
}
