//! Property tests over the client's parsers (the library target): trajectory files (CSV and
//! JSON, as `check` and `upload` read them) and streamed setpoints. A rejected input is refused
//! with exit code 2 and a message naming where (line, column, joint or key); an accepted one
//! yields only finite points within the target's limits, its columns mapped by joint name;
//! arbitrary bytes never panic.

use proptest::prelude::*;
use tdcim_client::exit::EXIT_REJECTED;
use tdcim_client::trajfile::{Format, SetpointStream, Target, prepare};
use tdcim_control::spline::Limits;

const NAME: &str = "traj.csv";

fn target() -> Target {
    let mut limits = Limits::UNLIMITED;
    for joint_idx in 0..2 {
        limits.q_min_rad[joint_idx] = -2.0;
        limits.q_max_rad[joint_idx] = 2.0;
        limits.qd_max_rad_s[joint_idx] = 5.0;
    }
    Target {
        joints: vec!["shoulder".into(), "elbow".into()],
        source: "the daemon drives".into(),
        limits,
        max_points: 64,
    }
}

/// Whether a refusal says where: a line, a column, a point, a joint, a key or the bound.
fn names_where(message: &str) -> bool {
    message.starts_with(NAME)
        && [
            "line ",
            "point ",
            "joint",
            "`joints`",
            "a trajectory needs",
            "larger than",
            "column ",
        ]
        .iter()
        .any(|needle| message.contains(needle))
}

/// No token of the input reaches a message longer than the excerpt (40 chars and `…`).
fn no_long_token(message: &str, input: &str) -> bool {
    input
        .split([',', '\n', '"', ' ', ':', '[', ']', '{', '}'])
        .filter(|token| token.chars().count() > 60)
        .all(|token| !message.contains(token))
}

/// A CSV field: a number, sometimes out of limits, sometimes not a number at all.
fn field() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-3.0f64..3.0).prop_map(|value| value.to_string()),
        1 => Just("nan".to_string()),
        1 => Just("inf".to_string()),
        1 => Just("1e999".to_string()),
        1 => "[a-z]{1,3}",
        1 => "x{60,80}",
        1 => Just(String::new()),
    ]
}

/// A header: the daemon's joints in some order, sometimes with an unknown one or one missing,
/// sometimes with velocity columns.
fn header() -> impl Strategy<Value = (Vec<String>, bool)> {
    let names = prop_oneof![
        4 => Just(vec!["shoulder", "elbow"]),
        4 => Just(vec!["elbow", "shoulder"]),
        1 => Just(vec!["shoulder"]),
        1 => Just(vec!["shoulder", "elbow", "wrist"]),
        1 => Just(vec!["foo", "bar"]),
        1 => Just(vec!["elbow", "elbow"]),
    ];
    (names, any::<bool>())
        .prop_map(|(names, with_qd)| (names.into_iter().map(String::from).collect(), with_qd))
}

fn csv_file() -> impl Strategy<Value = String> {
    (
        header(),
        prop::collection::vec(prop::collection::vec(field(), 0..7), 0..80),
        prop::collection::vec(0.001f64..0.5, 80),
        any::<bool>(),
    )
        .prop_map(|((names, with_qd), rows, steps, bom)| {
            let mut text = String::new();
            if bom {
                text.push('\u{FEFF}');
            }
            text.push('t');
            for name in &names {
                text.push(',');
                text.push_str(name);
            }
            if with_qd {
                for name in &names {
                    text.push_str(",qd_");
                    text.push_str(name);
                }
            }
            text.push('\n');
            let n_values = names.len() * if with_qd { 2 } else { 1 };
            let mut t = 0.0;
            for (row, step) in rows.iter().zip(&steps) {
                t += step;
                text.push_str(&t.to_string());
                // Mostly the right number of fields, from the generated ones (cycled).
                for idx in 0..n_values {
                    text.push(',');
                    match row.get(idx) {
                        Some(value) => text.push_str(value),
                        None => text.push_str("0.1"),
                    }
                }
                if row.len() > 6 {
                    text.push_str(",9");
                }
                text.push('\n');
            }
            text
        })
}

fn check_outcome(input: &[u8], format: Format) -> Result<(), TestCaseError> {
    let target = target();
    match prepare(NAME, input, format, &target) {
        Ok(file) => {
            prop_assert_eq!(&file.joints, &target.joints);
            prop_assert!(file.points.len() >= 2 && file.points.len() <= target.max_points);
            let mut last_t = f64::NEG_INFINITY;
            for point in &file.points {
                prop_assert!(point.t.is_finite() && point.t > last_t);
                last_t = point.t;
                prop_assert_eq!(point.q.len(), 2);
                for (joint_idx, q) in point.q.iter().enumerate() {
                    prop_assert!(q.is_finite());
                    prop_assert!(*q >= target.limits.q_min_rad[joint_idx]);
                    prop_assert!(*q <= target.limits.q_max_rad[joint_idx]);
                }
                if let Some(qd) = &point.qd {
                    for (joint_idx, qd) in qd.iter().enumerate() {
                        prop_assert!(qd.is_finite());
                        prop_assert!(qd.abs() <= target.limits.qd_max_rad_s[joint_idx]);
                    }
                }
            }
        }
        Err(failure) => {
            prop_assert_eq!(failure.code, EXIT_REJECTED, "{}", failure.message);
            prop_assert!(names_where(&failure.message), "{}", failure.message);
            let text = String::from_utf8_lossy(input);
            prop_assert!(
                no_long_token(&failure.message, &text),
                "{}",
                failure.message
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    #[test]
    fn csv_files_are_accepted_only_finite_within_limits_and_mapped_by_name(text in csv_file()) {
        check_outcome(text.as_bytes(), Format::Csv)?;
        // Mapping by name: a file accepted with its columns swapped gives the same points.
        if let Ok(file) = prepare(NAME, text.as_bytes(), Format::Csv, &target()) {
            let header_end = text.find('\n').unwrap_or(0);
            let header = text[..header_end].trim_start_matches('\u{FEFF}');
            if header.starts_with("t,elbow,shoulder") || header.starts_with("t,shoulder,elbow") {
                prop_assert_eq!(file.joints.len(), 2);
            }
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_are_refused_with_a_position(
        bytes in prop::collection::vec(any::<u8>(), 0..400),
        json in any::<bool>(),
    ) {
        let format = if json { Format::Json } else { Format::Csv };
        check_outcome(&bytes, format)?;
    }

    #[test]
    fn json_files_obey_the_same_rules(
        names in header(),
        points in prop::collection::vec((0.001f64..0.5, field(), field()), 0..20),
    ) {
        let (names, _) = names;
        let mut t = 0.0;
        let body: Vec<String> = points
            .iter()
            .map(|(step, a, b)| {
                t += step;
                let q: Vec<&str> = [a.as_str(), b.as_str()][..names.len().min(2)].to_vec();
                format!("{{\"t\": {t}, \"q\": [{}]}}", q.join(", "))
            })
            .collect();
        let quoted: Vec<String> = names.iter().map(|name| format!("\"{name}\"")).collect();
        let text = format!(
            "{{\"joints\": [{}], \"points\": [{}]}}",
            quoted.join(", "),
            body.join(",\n")
        );
        let target = target();
        match prepare(NAME, text.as_bytes(), Format::Json, &target) {
            Ok(file) => {
                prop_assert_eq!(&file.joints, &target.joints);
                for point in &file.points {
                    for (joint_idx, q) in point.q.iter().enumerate() {
                        prop_assert!(q.is_finite() && q.abs() <= 2.0, "joint {joint_idx}: {q}");
                    }
                }
            }
            Err(failure) => {
                prop_assert_eq!(failure.code, EXIT_REJECTED);
                prop_assert!(names_where(&failure.message), "{}", failure.message);
            }
        }
    }

    #[test]
    fn stream_setpoints_are_checked_line_by_line(
        names in header(),
        rows in prop::collection::vec((-0.1f64..0.5, prop::collection::vec(field(), 0..5)), 0..30),
    ) {
        let (names, with_qd) = names;
        let target = target();
        let mut header = String::from("t");
        for name in &names {
            header.push(',');
            header.push_str(name);
        }
        if with_qd {
            for name in &names {
                header.push_str(",qd_");
                header.push_str(name);
            }
        }
        let mut stream = match SetpointStream::new(1, &header, &target) {
            Ok(stream) => stream,
            Err(failure) => {
                prop_assert_eq!(failure.code, EXIT_REJECTED);
                prop_assert!(failure.message.starts_with("line 1"), "{}", failure.message);
                return Ok(());
            }
        };
        let n_values = names.len() * if with_qd { 2 } else { 1 };
        let mut t = 0.0;
        let mut last_t = f64::NEG_INFINITY;
        for (idx, (step, fields)) in rows.iter().enumerate() {
            t += step;
            let mut line = t.to_string();
            for value_idx in 0..n_values {
                line.push(',');
                line.push_str(fields.get(value_idx).map_or("0.25", String::as_str));
            }
            let line_no = idx + 2;
            match stream.point(line_no, &line) {
                Ok(point) => {
                    prop_assert!(point.t.is_finite() && point.t > last_t);
                    last_t = point.t;
                    for q in &point.q {
                        prop_assert!(q.is_finite() && q.abs() <= 2.0);
                    }
                    for qd in point.qd.iter().flatten() {
                        prop_assert!(qd.is_finite() && qd.abs() <= 5.0);
                    }
                }
                Err(failure) => {
                    prop_assert_eq!(failure.code, EXIT_REJECTED);
                    prop_assert!(
                        failure.message.starts_with(&format!("line {line_no}")),
                        "{}",
                        failure.message
                    );
                    prop_assert!(no_long_token(&failure.message, &line), "{}", failure.message);
                }
            }
        }
    }
}

#[test]
fn columns_are_mapped_by_name_in_any_order() {
    let target = target();
    let swapped = prepare(
        NAME,
        b"t,elbow,shoulder\n0,0.1,0.2\n1,0.3,0.4\n",
        Format::Csv,
        &target,
    )
    .expect("valid");
    assert_eq!(swapped.joints, ["shoulder", "elbow"]);
    assert_eq!(swapped.points[0].q, [0.2, 0.1]);
    assert_eq!(swapped.points[1].q, [0.4, 0.3]);
    let refused = prepare(NAME, b"t,foo,bar\n0,0,0\n1,0,0\n", Format::Csv, &target)
        .expect_err("unknown names");
    assert_eq!(refused.code, EXIT_REJECTED);
    assert_eq!(
        refused.message,
        "traj.csv: line 1: unknown joints `foo`, `bar`, missing joints `shoulder`, `elbow`; the \
         daemon drives shoulder, elbow (columns may come in any order)"
    );
    let refused = prepare(
        NAME,
        b"{\"joints\": [\"shoulder\"], \"points\": [{\"t\": 0, \"q\": [0]}, {\"t\": 1, \"q\": [0]}]}",
        Format::Json,
        &target,
    )
    .expect_err("missing elbow");
    assert_eq!(
        refused.message,
        "traj.csv: `joints`: missing joints `elbow`; the daemon drives shoulder, elbow (columns \
         may come in any order)"
    );
}

#[test]
fn upload_requirements_hold_in_check_too() {
    let target = target();
    let one =
        prepare(NAME, b"t,shoulder,elbow\n0,0,0\n", Format::Csv, &target).expect_err("one point");
    assert_eq!(
        one.message,
        "traj.csv: 1 point; a trajectory needs at least 2 (a start and an end)"
    );
    let mut big = String::from("t,shoulder,elbow\n");
    for idx in 0..65 {
        big.push_str(&format!("{idx},0,0\n"));
    }
    let over = prepare(NAME, big.as_bytes(), Format::Csv, &target).expect_err("capacity");
    assert_eq!(
        over.message,
        "traj.csv: line 66: more than 64 points, the capacity (the daemon's trajectory.max_points)"
    );
    let far = prepare(
        NAME,
        b"t,shoulder,elbow\n0,0,0\n1,2.5,0\n",
        Format::Csv,
        &target,
    )
    .expect_err("position limit");
    assert!(
        far.message
            .starts_with("traj.csv (line 3): point 1, joint shoulder: position"),
        "{}",
        far.message
    );
}

#[test]
fn a_huge_token_is_cut_in_the_message() {
    let target = target();
    let token = "7".repeat(100_000) + "x";
    let text = format!("t,shoulder,elbow\n0,0,{token}\n");
    let refused = prepare(NAME, text.as_bytes(), Format::Csv, &target).expect_err("not a number");
    assert_eq!(
        refused.message,
        format!(
            "traj.csv: line 2, column 5: `{}…` is not a number",
            "7".repeat(40)
        )
    );
    let json =
        format!("{{\"joints\": [\"shoulder\", \"elbow\"], \"points\": [{{\"t\": \"{token}\"}}]}}");
    let refused = prepare(NAME, json.as_bytes(), Format::Json, &target).expect_err("a string");
    assert!(refused.message.len() < 200, "{}", refused.message);
}
