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

/// Mbar against the configured inertia range (`joints[].inertia_kg_m2`): beyond twice the
/// smallest inertia is rejected input (exit 2) with the joint, the number, the norm and the
/// bound, said once; a file without the ranges passes and says, once, that Mbar is not
/// checked against the plant. On main any `mbar > 0` passed silently.
#[test]
fn check_config_refuses_mbar_beyond_the_inertia_range() {
    let dir = TempDir::new("checkconfig-inertia");
    let shipped =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    assert!(shipped.contains("mbar = 0.0058\n"));
    let path = dir.path().join("heavy.toml");
    std::fs::write(&path, shipped.replace("mbar = 0.0058\n", "mbar = 0.07\n")).unwrap();
    let (code, stdout, stderr) = check_config(&path);
    assert_eq!(code, 2, "stdout: {stdout}\nstderr: {stderr}");
    assert!(!stdout.contains("valid"), "{stdout}");
    assert_eq!(
        stderr.trim_end(),
        format!(
            "tdcimd: error: {}: key `joints[1].mbar`: joint elbow: mbar 0.07 with inertia_kg_m2 \
             [0.031, 0.031]: || I - M^-1 Mbar ||_2 = 1.2581 is not below 1 (the time-delay \
             estimate is not stable for every inertia in the range; bound 0 < mbar < 0.062 = 2 \
             x the smallest inertia)",
            path.display()
        )
    );
    // The shipped file carries the ranges: valid, nothing noted.
    let path = dir.path().join("shipped.toml");
    std::fs::write(&path, &shipped).unwrap();
    let (code, stdout, stderr) = check_config(&path);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(!stderr.contains("inertia_kg_m2"), "{stderr}");
    // Without the ranges: still valid (existing files keep working), and said once.
    let unranged: String = shipped
        .lines()
        .filter(|line| !line.starts_with("inertia_kg_m2"))
        .map(|line| format!("{line}\n"))
        .collect();
    let path = dir.path().join("unranged.toml");
    std::fs::write(&path, unranged.replace("mbar = 0.0058\n", "mbar = 0.07\n")).unwrap();
    let (code, stdout, stderr) = check_config(&path);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("valid (2 joints"), "{stdout}");
    assert_eq!(
        stderr.trim_end(),
        "tdcimd: note: joints shoulder, elbow have no inertia_kg_m2: Mbar is not checked \
         against the plant's inertia (docs/safety.md)"
    );
}

/// A user who may not write `/var/lib/tdcim/recordings` (a developer running tdcimd by hand,
/// here `nobody`) gets its flight recordings in `~/.local/state/tdcim/recordings`, and the
/// start line says where; before, the daemon refused to start.
#[test]
fn a_non_root_user_records_to_its_state_directory_and_is_told_where() {
    use std::io::{BufRead, BufReader};
    if !nix::unistd::geteuid().is_root() {
        eprintln!("skipped: needs root to become nobody (setpriv)");
        return;
    }
    let home = TempDir::new("xdghome");
    std::fs::set_permissions(
        home.path(),
        std::os::unix::fs::PermissionsExt::from_mode(0o777),
    )
    .unwrap();
    // nobody may not reach this checkout (a clone under a 0700 directory): it runs copies
    // from the 0777 home.
    let config = home.path().join("tdcimd.toml");
    std::fs::copy(
        workspace_root().join("daemon/config/paper-scara.toml"),
        &config,
    )
    .unwrap();
    let tdcimd = home.path().join("tdcimd");
    std::fs::copy(bin_dir().join("tdcimd"), &tdcimd).unwrap();
    for path in [&config, &tdcimd] {
        std::fs::set_permissions(path, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
    }
    let mut daemon = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&tdcimd)
        .arg("--config")
        .arg(&config)
        .args(["--instance", &format!("xdg{}", std::process::id())])
        .env("HOME", home.path())
        .env_remove("XDG_STATE_HOME")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The log (stderr) is read in its own thread to its end, so the daemon never blocks on a
    // full pipe; the test waits for the line (60 s only bound a failure).
    let stderr = BufReader::new(daemon.stderr.take().unwrap());
    let (line_tx, line_rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in stderr.lines().map_while(Result::ok) {
            if line.contains("flight recorder:") || line.contains("ERROR") {
                let _ = line_tx.send(line);
            }
        }
    });
    let line = line_rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .ok();
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(daemon.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    daemon.wait().unwrap();
    reader.join().unwrap();
    let line = line.expect("a start line about the flight recorder");
    let expected_dir = home.path().join(".local/state/tdcim/recordings");
    assert!(
        line.ends_with(&format!(
            "flight recorder: {} (/var/lib/tdcim/recordings is not writable for this user)",
            expected_dir.display()
        )),
        "{line}"
    );
    assert!(expected_dir.is_dir());
}

/// A daemon whose plant never comes does not wait silently: it says which service it waits
/// for and why, every few seconds, and gives up after `backend.open_timeout_s` with an error.
#[test]
fn a_daemon_without_its_plant_says_what_it_waits_for_and_gives_up() {
    let dir = TempDir::new("noplant");
    let instance = format!("noplant{}", std::process::id());
    let config = dir.path().join("tdcimd.toml");
    let text = std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
        .unwrap()
        .replace(
            "kind = \"iceoryx2\"\n",
            "kind = \"iceoryx2\"\nopen_timeout_s = 5\n",
        );
    std::fs::write(&config, text).unwrap();
    let output = Command::new(bin_dir().join("tdcimd"))
        .arg("--config")
        .arg(&config)
        .args(["--instance", &instance])
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    let waiting = format!(
        " s for the plant's services (`{instance}/tdcim/sensor`: does not exist (no plant has \
         created it)); is `tdcim-plant-sim serve` running with --instance `{instance}`? giving \
         up after backend.open_timeout_s = 5"
    );
    assert!(stderr.contains(&waiting), "no waiting line:\n{stderr}");
    assert!(
        stderr.contains(&format!(
            "the plant's services `{instance}/tdcim/sensor` did not appear within the open \
             timeout"
        )),
        "{stderr}"
    );
}
