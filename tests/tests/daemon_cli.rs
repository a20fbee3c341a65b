//! `tdcimd check-config` as an integrator runs it: a file that does not pass exits 2 (rejected
//! input, as the client's exit 2), with each error said exactly once and naming the file and
//! the key; a valid file exits 0 and says so.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::process::Command;

use tdcim_tests::{TempDir, bin_dir, workspace_root};

/// Runs `tdcimd check-config FILE`: (exit code, stdout, stderr).
fn check_config(file: &std::path::Path) -> (i32, String, String) {
    let output = Command::new(bin_dir().join("tdcimd"))
        .arg("check-config")
        .arg(file)
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn check_config_rejects_with_exit_2_and_says_it_once() {
    let dir = TempDir::new("checkconfig");
    let shipped =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    // One bad value and one unknown key, each in its own file: the family is "a file that
    // does not pass", whatever the reason.
    let cases = [
        (
            "rate.toml",
            shipped.replace("rate_hz = 1000", "rate_hz = 0"),
            "rate_hz",
        ),
        (
            "typo.toml",
            shipped.replace("rate_hz = 1000", "rate_hz = 1000\nrate_hx = 1000"),
            "rate_hx",
        ),
    ];
    for (name, text, key) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let (code, stdout, stderr) = check_config(&path);
        assert_eq!(
            code, 2,
            "{name}: exit {code}\nstdout: {stdout}\nstderr: {stderr}"
        );
        assert!(
            !stdout.contains("valid"),
            "{name}: said valid on stdout: {stdout}"
        );
        // Said once: one error header (a logged copy would add an "ERROR" line), naming the
        // file, and the key somewhere in the message.
        let headers: Vec<&str> = stderr
            .lines()
            .filter(|line| line.contains("error"))
            .collect();
        assert_eq!(headers.len(), 1, "{name}: said more than once:\n{stderr}");
        assert!(
            headers[0].starts_with("tdcimd: error: ") && headers[0].contains(name),
            "{name}: the error does not name the file: {}",
            headers[0]
        );
        assert!(stderr.contains(key), "{name}: `{key}` not named:\n{stderr}");
    }
    let path = dir.path().join("good.toml");
    std::fs::write(&path, &shipped).unwrap();
    let (code, stdout, stderr) = check_config(&path);
    assert_eq!(code, 0, "shipped config: {stdout}{stderr}");
    assert!(
        stdout.contains("valid (2 joints: shoulder, elbow"),
        "{stdout}"
    );
}
