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
    let (code, err) = tools(&["experiment", "subcount", "--family", "0"]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("--family") && err.contains("1..=1000"),
        "{err}"
    );
    let (code, err) = tools(&[
        "experiment",
        "subcount",
        "--family",
        "3",
        "--plant",
        "p.toml",
    ]);
    assert_ne!(code, Some(0));
    assert!(err.contains("--family") && err.contains("--plant"), "{err}");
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

/// The experiments find their presets from any working directory: the
/// quick chapter 3 experiment run from an empty temporary directory writes
/// its JSON there, and the chapter 4 one reads its presets before it
/// refuses a missing recording (the error names the recording, not a
/// preset).
#[test]
fn experiments_run_from_another_directory() {
    let dir = std::env::temp_dir().join(format!("tools-cwd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_tools"))
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["experiment", "ffmpc", "--quick", "--json", "ffmpc.json"]);
    assert_eq!(code, Some(0), "{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ffmpc.json")).unwrap()).unwrap();
    assert!(report["samples"].as_u64().unwrap() > 0, "{report}");
    let (code, err) = run(&["experiment", "contour", "--telemetry", "missing.csv"]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("missing.csv") && !err.contains("config/"),
        "{err}"
    );
    let (code, err) = run(&["qp", "bench", "--repeat", "1", "--json", "qp.json"]);
    assert_eq!(code, Some(0), "{err}");
    let bench: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("qp.json")).unwrap()).unwrap();
    assert!(bench["problems"].as_array().unwrap().len() >= 20, "{bench}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn qp_solve_reports_a_non_convex_p_in_every_kkt_mode() {
    // P = diag(1, -1) in a box: the origin is a saddle, not a minimum.
    let file = std::env::temp_dir().join(format!("tools-saddle-{}.json", std::process::id()));
    std::fs::write(
        &file,
        r#"{"name": "saddle", "n": 2, "m": 4, "p": 0,
            "P": [[1.0, 0.0], [0.0, -1.0]], "q": [0.0, 0.0], "r": 0.0,
            "G": [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
            "h": [1.0, 1.0, 1.0, 1.0], "A": [], "b": [], "objective": null}"#,
    )
    .unwrap();
    for kkt in ["full", "reduced"] {
        let (code, out, err) = tools_at_root(&[
            "qp",
            "solve",
            file.to_str().unwrap(),
            "--kkt",
            kkt,
            "--json",
        ]);
        assert_eq!(code, Some(0), "{err}");
        let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(v["status"], "non_convex", "{kkt}: {v}");
        assert!(v["objective"].is_null(), "{v}");
    }
    let _ = std::fs::remove_file(&file);
}
