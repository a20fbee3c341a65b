//! Hostile input for the daemon's configuration parser: arbitrary text, and mutations of the
//! shipped example (bytes flipped, lines dropped or duplicated, values replaced by extreme or
//! non-finite numbers) never panic; they load or fail with a message. (The CAN decoders have
//! their own property tests in `tdcim-can`; the client's trajectory-file parsers are not
//! exposed as a library, so they are not covered here.)

use std::path::Path;

use proptest::prelude::*;
use tdcimd::config::DaemonConfig;

fn example() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/config/full-example.toml");
    std::fs::read_to_string(&path).unwrap_or_else(|error| panic!("{}: {error}", path.display()))
}

fn parse(text: &str) {
    match DaemonConfig::parse(Path::new("fuzz.toml"), text) {
        Ok(config) => {
            // A config that loads is usable: these never panic either.
            let _ = config.controller_config();
            let _ = config.safety_limits();
        }
        Err(error) => assert!(!error.to_string().is_empty()),
    }
}

const EXTREME: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "18446744073709551616",
    "-1",
    "\"\"",
    "[]",
    "[1, 2, 3]",
    "true",
    "{}",
    "\"x\"",
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        parse(&text);
    }

    #[test]
    fn flipped_bytes_never_panic(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        let mut bytes = example().into_bytes();
        for (position, value) in flips {
            let idx = position % bytes.len();
            bytes[idx] = value;
        }
        parse(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn mutated_lines_never_panic(
        edits in proptest::collection::vec((any::<usize>(), 0u8..3, 0usize..EXTREME.len()), 1..6)
    ) {
        let mut lines: Vec<String> = example().lines().map(str::to_string).collect();
        for (position, kind, value_idx) in edits {
            if lines.is_empty() {
                break;
            }
            let idx = position % lines.len();
            match kind {
                0 => {
                    lines.remove(idx);
                }
                1 => {
                    let line = lines[idx].clone();
                    lines.insert(idx, line);
                }
                _ => {
                    if let Some((key, _)) = lines[idx].split_once('=') {
                        lines[idx] = format!("{key}= {}", EXTREME[value_idx]);
                    }
                }
            }
        }
        parse(&lines.join("\n"));
    }
}
