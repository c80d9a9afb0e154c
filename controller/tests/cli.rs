//! The `controller` binary's own errors: bad files and flags name what is
//! wrong; without a plant it gives up after `loop.start-timeout-s` with a
//! hint.

use std::process::Command;

fn controller(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_controller"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A file in the temporary directory, removed when dropped (a failing
/// test too leaves nothing behind).
struct Temp(String);

impl std::ops::Deref for Temp {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl Drop for Temp {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn temp(name: &str, text: &str) -> Temp {
    let p = std::env::temp_dir().join(format!("controller-cli-{}-{name}", std::process::id()));
    std::fs::write(&p, text).unwrap();
    Temp(p.display().to_string())
}

#[test]
fn bad_files_and_flags_are_named() {
    let (code, err) = controller(&["--config", "nope.toml", "--plant", "config/maps.toml"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("nope.toml"), "{err}");
    let bad = temp("prio.toml", "[rt]\npriority = 0\n");
    let (code, err) = controller(&["--config", &bad, "--plant", "config/maps.toml"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("rt.priority") && err.contains("1 to 99"),
        "{err}"
    );
    let (code, err) = controller(&[
        "--config",
        "config/controller-maps.toml",
        "--plant",
        "config/maps.toml",
        "--mode",
        "fast",
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("fast") && err.contains("lockstep"), "{err}");
    let (code, err) = controller(&[
        "--config",
        "config/controller-maps.toml",
        "--plant",
        "config/maps.toml",
        "--domain",
        "a b",
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--domain"), "{err}");
}

#[test]
fn without_a_plant_it_gives_up_with_a_hint() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/controller-maps.toml"
    ))
    .unwrap();
    let cfg = temp(
        "short.toml",
        &base.replace("start-timeout-s = 10.0", "start-timeout-s = 0.3"),
    );
    let domain = format!("ctl-cli-{}", std::process::id());
    let (code, err) = controller(&[
        "--config",
        &cfg,
        "--plant",
        "config/maps.toml",
        "--mode",
        "lockstep",
        "--domain",
        &domain,
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("no valid encoder frame") && err.contains(&domain),
        "{err}"
    );
    shared_msgs::ipc::remove_domain_files(&shared_msgs::Domain::new(&domain).unwrap()).unwrap();
}
