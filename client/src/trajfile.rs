//! Trajectory files: CSV (`t,<joint names>[,qd_<name>...]`) and JSON
//! (`{"joints": [...], "points": [{"t": .., "q": [..], "qd": [..]}]}`), read with errors that
//! carry line and column, written in Rust's shortest round-trip float form; and their check
//! through tdcim-control's spline validation before anything is sent.

use std::fmt;
use std::path::Path;

use crate::exit::Failure;
use crate::input::{decode_text, excerpt, shorten_words};

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{
    FillOptions, Interpolation, JointSpline, Knot, Limits, Start, TrajectoryReject,
};

/// One point of a trajectory file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilePoint {
    /// Time from the start (s).
    pub t: f64,
    /// Positions (rad), one per joint.
    pub q: Vec<f64>,
    /// Velocities (rad/s), one per joint, if given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qd: Option<Vec<f64>>,
}

/// A joint-space trajectory as stored in a file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrajFile {
    /// Joint names, in the daemon's order.
    pub joints: Vec<String>,
    /// Points, in time order.
    pub points: Vec<FilePoint>,
}

/// A parse error with its position (1-based line and column; column 0 if unknown).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParseError {
    /// Line, from 1.
    pub line: usize,
    /// Column (characters), from 1; 0 when only the line is known.
    pub column: usize,
    /// What is wrong and what to do.
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.column == 0 {
            write!(f, "line {}: {}", self.line, self.message)
        } else {
            write!(
                f,
                "line {}, column {}: {}",
                self.line, self.column, self.message
            )
        }
    }
}

impl std::error::Error for ParseError {}

/// File format, from the extension or an explicit choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Comma-separated values with a header.
    Csv,
    /// JSON object.
    Json,
}

impl Format {
    /// `.json` is JSON, everything else CSV.
    pub fn of_path(path: &Path) -> Format {
        match path.extension().and_then(|ext| ext.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("json") => Format::Json,
            _ => Format::Csv,
        }
    }
}

impl TrajFile {
    /// Parses `text` in `format`, refusing more than `max_points` points as soon as the next
    /// one starts (so a huge file costs no more than `max_points` points of memory).
    pub fn parse(text: &str, format: Format, max_points: usize) -> Result<TrajFile, ParseError> {
        match format {
            Format::Csv => parse_csv(text, max_points),
            Format::Json => parse_json(text, max_points),
        }
    }

    /// The same trajectory with its columns in the order of `target` (the daemon's joint
    /// names): every target joint must be in the file once, and nothing else. Returns the
    /// problem (unknown and missing names) otherwise; `source` says where `target` comes from
    /// (e.g. "the daemon drives").
    pub fn mapped_to(&self, target: &[String], source: &str) -> Result<TrajFile, String> {
        let order = joint_order(&self.joints, target, source)?;
        let reorder = |values: &Vec<f64>| order.iter().map(|&from| values[from]).collect();
        Ok(TrajFile {
            joints: target.to_vec(),
            points: self
                .points
                .iter()
                .map(|point| FilePoint {
                    t: point.t,
                    q: reorder(&point.q),
                    qd: point.qd.as_ref().map(reorder),
                })
                .collect(),
        })
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// Whether every point carries velocities.
    pub fn has_velocity(&self) -> bool {
        !self.points.is_empty() && self.points.iter().all(|point| point.qd.is_some())
    }

    /// Writes the file in `format`.
    pub fn to_text(&self, format: Format) -> String {
        match format {
            Format::Json => {
                // Serialising plain numbers and strings cannot fail.
                serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
            }
            Format::Csv => {
                let mut out = String::from("t");
                for name in &self.joints {
                    out.push(',');
                    out.push_str(name);
                }
                let with_qd = self.has_velocity();
                if with_qd {
                    for name in &self.joints {
                        out.push_str(",qd_");
                        out.push_str(name);
                    }
                }
                out.push('\n');
                for point in &self.points {
                    out.push_str(&point.t.to_string());
                    for q in &point.q {
                        out.push(',');
                        out.push_str(&q.to_string());
                    }
                    if let (true, Some(qd)) = (with_qd, &point.qd) {
                        for value in qd {
                            out.push(',');
                            out.push_str(&value.to_string());
                        }
                    }
                    out.push('\n');
                }
                out
            }
        }
    }

    /// The points as spline knots.
    pub fn knots(&self) -> Vec<Knot> {
        self.points
            .iter()
            .map(|point| {
                let mut q_rad = [0.0; MAX_JOINTS];
                for (slot, value) in q_rad.iter_mut().zip(&point.q) {
                    *slot = *value;
                }
                let qd_rad_s = point.qd.as_ref().map(|qd| {
                    let mut array = [0.0; MAX_JOINTS];
                    for (slot, value) in array.iter_mut().zip(qd) {
                        *slot = *value;
                    }
                    array
                });
                Knot {
                    t_s: point.t,
                    q_rad,
                    qd_rad_s,
                    qdd_rad_s2: None,
                }
            })
            .collect()
    }

    /// The interpolation the daemon will use for these points: quintic through the given
    /// velocities, or the C2 cubic at rest.
    pub fn interpolation(&self) -> Interpolation {
        if self.has_velocity() {
            Interpolation::Quintic
        } else {
            Interpolation::CubicAtRest
        }
    }

    /// Checks the trajectory with the spline validation under `limits` (finite numbers,
    /// strictly increasing time, limits densely on the curve), as the daemon will. The start
    /// position is not checked here (only the daemon knows it).
    pub fn check(&self, limits: &Limits) -> Result<(), TrajectoryReject> {
        let n_joints = self.n_joints().min(MAX_JOINTS);
        let mut spline = JointSpline::with_capacity(self.points.len().max(1), n_joints);
        spline.fill(
            &self.knots(),
            limits,
            &FillOptions {
                interpolation: self.interpolation(),
                knot_joints: self.n_joints(),
            },
            &Start::Unchecked,
        )
    }
}

/// Where each point came from in the file (1-based line), for messages.
pub fn csv_point_line(text: &str, point: usize) -> Option<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, line)| !is_skipped(line))
        .nth(point + 1)
        .map(|(idx, _)| idx + 1)
}

fn is_skipped(line: &str) -> bool {
    let trimmed = line.trim();
    trimmed.is_empty() || trimmed.starts_with('#')
}

/// Splits a CSV line into (1-based column, field) pairs; fields are trimmed.
fn fields(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (idx, ch) in line.char_indices() {
        if ch == ',' {
            out.push((start, &line[start..idx]));
            start = idx + 1;
        }
    }
    out.push((start, &line[start..]));
    out.into_iter()
        .map(|(byte_start, raw)| {
            let leading = raw.len() - raw.trim_start().len();
            let column = line[..byte_start + leading].chars().count() + 1;
            (column, raw.trim())
        })
        .collect()
}

/// For each joint of `target`, the index of its column among `file_joints`; an error names
/// the unknown and the missing joints.
pub fn joint_order(
    file_joints: &[String],
    target: &[String],
    source: &str,
) -> Result<Vec<usize>, String> {
    let unknown: Vec<String> = file_joints
        .iter()
        .filter(|name| !target.contains(name))
        .map(|name| format!("`{}`", excerpt(name)))
        .collect();
    let missing: Vec<String> = target
        .iter()
        .filter(|name| !file_joints.contains(name))
        .map(|name| format!("`{name}`"))
        .collect();
    if unknown.is_empty() && missing.is_empty() {
        // Names are unique in the file (the parser refuses a repeat), so this is a permutation.
        return Ok(target
            .iter()
            .filter_map(|name| file_joints.iter().position(|known| known == name))
            .collect());
    }
    let mut parts = Vec::new();
    if !unknown.is_empty() {
        parts.push(format!("unknown joints {}", unknown.join(", ")));
    }
    if !missing.is_empty() {
        parts.push(format!("missing joints {}", missing.join(", ")));
    }
    Err(format!(
        "{}; {source} {} (columns may come in any order)",
        parts.join(", "),
        target.join(", ")
    ))
}

/// The header of a CSV trajectory or setpoint stream: `t,<joints>[,qd_<joint>...]`.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvHeader {
    /// Joint names, in the file's column order.
    pub joints: Vec<String>,
    /// Whether `qd_<joint>` columns follow the positions.
    pub with_qd: bool,
}

impl CsvHeader {
    /// Parses the header line `header` (line `line_no`).
    pub fn parse(line_no: usize, header: &str) -> Result<CsvHeader, ParseError> {
        parse_csv_header(line_no, header)
    }

    /// Number of columns of a row.
    pub fn n_columns(&self) -> usize {
        1 + self.joints.len() * if self.with_qd { 2 } else { 1 }
    }

    /// Parses one data row (line `line_no`): every field a finite number, as many as the
    /// header has columns.
    pub fn parse_row(&self, line_no: usize, line: &str) -> Result<FilePoint, ParseError> {
        let n_joints = self.joints.len();
        let n_columns = self.n_columns();
        let row = fields(line);
        if row.len() != n_columns {
            let column = if row.len() > n_columns {
                row[n_columns].0
            } else {
                line.chars().count() + 1
            };
            return Err(ParseError {
                line: line_no,
                column,
                message: format!("{} fields, the header has {n_columns} columns", row.len()),
            });
        }
        let mut values = Vec::with_capacity(n_columns);
        for (column, field) in row {
            let value: f64 = field.parse().map_err(|_| ParseError {
                line: line_no,
                column,
                message: format!("`{}` is not a number", excerpt(field)),
            })?;
            if !value.is_finite() {
                return Err(ParseError {
                    line: line_no,
                    column,
                    message: format!("`{}` is not a finite number", excerpt(field)),
                });
            }
            values.push(value);
        }
        Ok(FilePoint {
            t: values[0],
            q: values[1..=n_joints].to_vec(),
            qd: self.with_qd.then(|| values[1 + n_joints..].to_vec()),
        })
    }
}

fn parse_csv_header(header_line: usize, header: &str) -> Result<CsvHeader, ParseError> {
    let header_fields = fields(header);
    let (t_column, t_name) = header_fields[0];
    if t_name != "t" && t_name != "t_s" {
        return Err(ParseError {
            line: header_line,
            column: t_column,
            message: format!(
                "the first column must be `t` (time, s), found `{}`",
                excerpt(t_name)
            ),
        });
    }
    let mut joints: Vec<String> = Vec::new();
    let mut velocity_names: Vec<(usize, String)> = Vec::new();
    for &(column, name) in &header_fields[1..] {
        if name.is_empty() {
            return Err(ParseError {
                line: header_line,
                column,
                message: "empty column name".into(),
            });
        }
        if joints.len() + velocity_names.len() >= 2 * MAX_JOINTS {
            return Err(ParseError {
                line: header_line,
                column,
                message: format!(
                    "more than {} columns after `t`; at most {MAX_JOINTS} joints (and their \
                     `qd_` columns) are supported",
                    2 * MAX_JOINTS
                ),
            });
        }
        if let Some(joint) = name.strip_prefix("qd_") {
            velocity_names.push((column, joint.to_string()));
        } else if !velocity_names.is_empty() {
            return Err(ParseError {
                line: header_line,
                column,
                message: format!(
                    "position column `{}` after the velocity columns; put every `qd_<name>` \
                     column after the positions",
                    excerpt(name)
                ),
            });
        } else if joints.iter().any(|known| known == name) {
            return Err(ParseError {
                line: header_line,
                column,
                message: format!("joint `{}` appears twice", excerpt(name)),
            });
        } else {
            joints.push(name.to_string());
        }
    }
    if joints.is_empty() {
        return Err(ParseError {
            line: header_line,
            column: header.chars().count() + 1,
            message: "no joint columns; expected `t,<joint names>`".into(),
        });
    }
    if joints.len() > MAX_JOINTS {
        return Err(ParseError {
            line: header_line,
            column: 0,
            message: format!("{} joints, at most {MAX_JOINTS} supported", joints.len()),
        });
    }
    if !velocity_names.is_empty() {
        if velocity_names.len() != joints.len() {
            return Err(ParseError {
                line: header_line,
                column: velocity_names[0].0,
                message: format!(
                    "{} velocity columns for {} joints; give `qd_<name>` for every joint or none",
                    velocity_names.len(),
                    joints.len()
                ),
            });
        }
        for ((column, name), joint) in velocity_names.iter().zip(&joints) {
            if name != joint {
                return Err(ParseError {
                    line: header_line,
                    column: *column,
                    message: format!(
                        "expected `qd_{}` here, found `qd_{}`",
                        excerpt(joint),
                        excerpt(name)
                    ),
                });
            }
        }
    }
    Ok(CsvHeader {
        with_qd: !velocity_names.is_empty(),
        joints,
    })
}

/// The 1-based line of a CSV file's header (its first line that is not blank or a comment).
pub fn csv_header_line(text: &str) -> usize {
    text.lines()
        .position(|line| !is_skipped(line))
        .map_or(1, |idx| idx + 1)
}

fn parse_csv(text: &str, max_points: usize) -> Result<TrajFile, ParseError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(idx, line)| (idx + 1, line.trim_end_matches('\r')))
        .filter(|(_, line)| !is_skipped(line));
    let Some((header_line, header)) = lines.next() else {
        return Err(ParseError {
            line: 1,
            column: 0,
            message: "the file is empty; expected a header `t,<joint names>`".into(),
        });
    };
    let header = parse_csv_header(header_line, header)?;
    let mut points = Vec::new();
    for (line_no, line) in lines {
        if points.len() >= max_points {
            return Err(ParseError {
                line: line_no,
                column: 0,
                message: too_many_points(max_points),
            });
        }
        points.push(header.parse_row(line_no, line)?);
    }
    if points.is_empty() {
        return Err(ParseError {
            line: header_line + 1,
            column: 0,
            message: "no points after the header".into(),
        });
    }
    Ok(TrajFile {
        joints: header.joints,
        points,
    })
}

fn too_many_points(max_points: usize) -> String {
    format!("more than {max_points} points, the capacity (the daemon's trajectory.max_points)")
}

fn parse_json(text: &str, max_points: usize) -> Result<TrajFile, ParseError> {
    let mut deserializer = serde_json::Deserializer::from_str(text);
    let file = FileSeed { max_points }
        .deserialize(&mut deserializer)
        .and_then(|file| deserializer.end().map(|()| file))
        .map_err(|error| ParseError {
            line: error.line(),
            column: error.column(),
            message: shorten_words(error.to_string().split(" at line ").next().unwrap_or("")),
        })?;
    Ok(file)
}

/// Deserialises the top-level object; when `joints` precedes `points` (as this tool writes
/// it), every point's length is checked while parsing, so the error carries its position.
struct FileSeed {
    max_points: usize,
}

impl<'de> DeserializeSeed<'de> for FileSeed {
    type Value = TrajFile;
    fn deserialize<D: de::Deserializer<'de>>(self, deserializer: D) -> Result<TrajFile, D::Error> {
        deserializer.deserialize_map(FileVisitor {
            max_points: self.max_points,
        })
    }
}

struct FileVisitor {
    max_points: usize,
}

impl<'de> Visitor<'de> for FileVisitor {
    type Value = TrajFile;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(r#"an object {"joints": [names], "points": [{"t", "q", "qd"?}]}"#)
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<TrajFile, A::Error> {
        let mut joints: Option<Vec<String>> = None;
        let mut points: Option<Vec<FilePoint>> = None;
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "joints" => {
                    let names: Vec<String> = map.next_value()?;
                    if names.is_empty() || names.len() > MAX_JOINTS {
                        return Err(de::Error::custom(format!(
                            "`joints` has {} names, expected 1..={MAX_JOINTS}",
                            names.len()
                        )));
                    }
                    if let Some((idx, name)) = names
                        .iter()
                        .enumerate()
                        .find(|(idx, name)| names[..*idx].contains(name))
                    {
                        return Err(de::Error::custom(format!(
                            "`joints`: `{}` appears twice (entries {} and {idx})",
                            excerpt(name),
                            names[..idx]
                                .iter()
                                .position(|known| known == name)
                                .unwrap_or(0)
                        )));
                    }
                    joints = Some(names);
                }
                "points" => {
                    let n_joints = joints.as_ref().map(Vec::len);
                    points = Some(map.next_value_seed(PointsSeed {
                        n_joints,
                        max_points: self.max_points,
                    })?);
                }
                other => {
                    return Err(de::Error::custom(format!(
                        "unknown field `{}`, expected `joints` or `points`",
                        excerpt(other)
                    )));
                }
            }
        }
        let joints = joints.ok_or_else(|| de::Error::missing_field("joints"))?;
        let points = points.ok_or_else(|| de::Error::missing_field("points"))?;
        if points.is_empty() {
            return Err(de::Error::custom("`points` is empty"));
        }
        for (idx, point) in points.iter().enumerate() {
            check_point_lengths(point, joints.len())
                .map_err(|message| de::Error::custom(format!("point {idx}: {message}")))?;
        }
        Ok(TrajFile { joints, points })
    }
}

struct PointsSeed {
    n_joints: Option<usize>,
    max_points: usize,
}

impl<'de> DeserializeSeed<'de> for PointsSeed {
    type Value = Vec<FilePoint>;
    fn deserialize<D: de::Deserializer<'de>>(
        self,
        deserializer: D,
    ) -> Result<Self::Value, D::Error> {
        deserializer.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for PointsSeed {
    type Value = Vec<FilePoint>;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of points")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut points = Vec::new();
        while let Some(point) = seq.next_element_seed(PointSeed {
            n_joints: self.n_joints,
            idx: points.len(),
        })? {
            if points.len() >= self.max_points {
                return Err(de::Error::custom(too_many_points(self.max_points)));
            }
            points.push(point);
        }
        Ok(points)
    }
}

/// One point, checked against the joint count right after it is read, so that the error
/// carries the position of its end.
struct PointSeed {
    n_joints: Option<usize>,
    idx: usize,
}

impl<'de> DeserializeSeed<'de> for PointSeed {
    type Value = FilePoint;
    fn deserialize<D: de::Deserializer<'de>>(self, deserializer: D) -> Result<FilePoint, D::Error> {
        deserializer.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for PointSeed {
    type Value = FilePoint;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(r#"a point {"t": s, "q": [rad...], "qd": [rad/s...]}"#)
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<FilePoint, A::Error> {
        let idx = self.idx;
        let check_len = |field: &str, values: &Vec<f64>| -> Result<(), A::Error> {
            match self.n_joints {
                Some(n_joints) if values.len() != n_joints => Err(de::Error::custom(format!(
                    "point {idx}: `{field}` has {} values, expected {n_joints} (one per joint)",
                    values.len()
                ))),
                _ => Ok(()),
            }
        };
        let (mut t, mut q, mut qd) = (None, None, None);
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "t" => t = Some(map.next_value::<f64>()?),
                "q" => {
                    let values: Vec<f64> = map.next_value()?;
                    check_len("q", &values)?;
                    q = Some(values);
                }
                "qd" => {
                    let values: Vec<f64> = map.next_value()?;
                    check_len("qd", &values)?;
                    qd = Some(values);
                }
                other => {
                    return Err(de::Error::custom(format!(
                        "point {idx}: unknown field `{}`, expected `t`, `q` or `qd`",
                        excerpt(other)
                    )));
                }
            }
        }
        let t = t.ok_or_else(|| de::Error::custom(format!("point {idx}: missing `t`")))?;
        let q = q.ok_or_else(|| de::Error::custom(format!("point {idx}: missing `q`")))?;
        Ok(FilePoint { t, q, qd })
    }
}

fn check_point_lengths(point: &FilePoint, n_joints: usize) -> Result<(), String> {
    if point.q.len() != n_joints {
        return Err(format!(
            "`q` has {} values, expected {n_joints} (one per joint)",
            point.q.len()
        ));
    }
    if let Some(qd) = &point.qd
        && qd.len() != n_joints
    {
        return Err(format!(
            "`qd` has {} values, expected {n_joints} (one per joint)",
            qd.len()
        ));
    }
    if !point.t.is_finite() {
        return Err("`t` is not finite".into());
    }
    Ok(())
}

/// The capacity a daemon has by default (`trajectory.max_points`), for an offline `check`.
pub const DEFAULT_MAX_POINTS: usize = 8192;
/// Bytes a trajectory file may hold besides its rows (header, comments), for the read bound.
pub const HEADER_ALLOWANCE_BYTES: usize = 64 * 1024;
/// Bytes per point a trajectory file may use, for the read bound (a row of 33 shortest
/// round-trip numbers needs under 900).
pub const MAX_ROW_BYTES: usize = 2048;

/// What a trajectory is checked against before anything is sent: the joint names its columns
/// are mapped by (the daemon's), the limits and the capacity.
#[derive(Clone, Debug)]
pub struct Target {
    /// Joint names in the daemon's order.
    pub joints: Vec<String>,
    /// Where the names come from, for messages ("the daemon drives", "--joints gives").
    pub source: String,
    /// Limits the curve must keep (positions, velocities, accelerations).
    pub limits: Limits,
    /// Most points a trajectory may have.
    pub max_points: usize,
}

impl Target {
    /// The read bound for a file under this target, bytes.
    pub fn max_bytes(&self) -> usize {
        HEADER_ALLOWANCE_BYTES.saturating_add(self.max_points.saturating_mul(MAX_ROW_BYTES))
    }
}

/// Every check an upload makes before it sends a byte, on the raw bytes of a file called
/// `name`: UTF-8 text (a leading BOM stripped, binary refused with its position), syntax,
/// at most `target.max_points` and at least 2 points, columns mapped by joint name (unknown
/// and missing names refused), and the spline validation under `target.limits`. Returns the
/// trajectory with its columns in the target's order. Every refusal is exit code 2 with a
/// message naming the file and the line, column or joint.
pub fn prepare(
    name: &str,
    bytes: &[u8],
    format: Format,
    target: &Target,
) -> Result<TrajFile, Failure> {
    if bytes.len() > target.max_bytes() {
        return Err(Failure::rejected(format!(
            "{name}: larger than {} bytes, the bound for {} points",
            target.max_bytes(),
            target.max_points
        )));
    }
    let text = decode_text(bytes).map_err(|error| Failure::rejected(format!("{name}: {error}")))?;
    let file = TrajFile::parse(text, format, target.max_points)
        .map_err(|error| Failure::rejected(format!("{name}: {error}")))?;
    if file.points.len() < 2 {
        return Err(Failure::rejected(format!(
            "{name}: {} point; a trajectory needs at least 2 (a start and an end)",
            file.points.len()
        )));
    }
    let mapped = file
        .mapped_to(&target.joints, &target.source)
        .map_err(|message| {
            let location = match format {
                Format::Csv => format!("line {}", csv_header_line(text)),
                Format::Json => "`joints`".to_string(),
            };
            Failure::rejected(format!("{name}: {location}: {message}"))
        })?;
    if let Err(reject) = mapped.check(&target.limits) {
        let location = match (format, reject.point()) {
            (Format::Csv, Some(point)) => csv_point_line(text, point)
                .map(|line| format!(" (line {line})"))
                .unwrap_or_default(),
            _ => String::new(),
        };
        return Err(Failure::rejected(format!(
            "{name}{location}: {}; fix the file and retry",
            reject.named(&mapped.joints)
        )));
    }
    Ok(mapped)
}

/// A stream of setpoints (`tdcim-client stream`), line by line: a CSV header mapped by joint
/// name like a trajectory file, then rows each checked on its own: finite numbers, time
/// strictly increasing, positions within the target's position limits, given velocities
/// within its velocity limits. Nothing is buffered beyond the current line.
#[derive(Clone, Debug)]
pub struct SetpointStream {
    header: CsvHeader,
    order: Vec<usize>,
    joints: Vec<String>,
    limits: Limits,
    last_t_s: Option<f64>,
}

impl SetpointStream {
    /// Starts a stream from its header line (line `line_no`).
    pub fn new(line_no: usize, header: &str, target: &Target) -> Result<Self, Failure> {
        let header = CsvHeader::parse(line_no, header)
            .map_err(|error| Failure::rejected(error.to_string()))?;
        let order = joint_order(&header.joints, &target.joints, &target.source)
            .map_err(|message| Failure::rejected(format!("line {line_no}: {message}")))?;
        Ok(SetpointStream {
            header,
            order,
            joints: target.joints.clone(),
            limits: target.limits,
            last_t_s: None,
        })
    }

    /// A stream of points already in the target's joint order (resampled from a file): only
    /// [`Self::accept`] is meaningful.
    pub fn from_target(target: &Target) -> Self {
        SetpointStream {
            header: CsvHeader {
                joints: target.joints.clone(),
                with_qd: true,
            },
            order: (0..target.joints.len()).collect(),
            joints: target.joints.clone(),
            limits: target.limits,
            last_t_s: None,
        }
    }

    /// The setpoint of row `line` (line `line_no`), in the target's joint order.
    pub fn point(&mut self, line_no: usize, line: &str) -> Result<FilePoint, Failure> {
        let raw = self
            .header
            .parse_row(line_no, line)
            .map_err(|error| Failure::rejected(error.to_string()))?;
        let reorder = |values: &Vec<f64>| self.order.iter().map(|&from| values[from]).collect();
        let point = FilePoint {
            t: raw.t,
            q: reorder(&raw.q),
            qd: raw.qd.as_ref().map(reorder),
        };
        self.accept(&point)
            .map_err(|message| Failure::rejected(format!("line {line_no}: {message}")))?;
        Ok(point)
    }

    /// Checks a setpoint (in the target's joint order) against the previous one's time and the
    /// limits, and makes it the previous one.
    pub fn accept(&mut self, point: &FilePoint) -> Result<(), String> {
        self.check(point)?;
        self.last_t_s = Some(point.t);
        Ok(())
    }

    fn check(&self, point: &FilePoint) -> Result<(), String> {
        if !point.t.is_finite() {
            return Err(format!("time {} s is not finite", point.t));
        }
        if let Some(last) = self.last_t_s
            && point.t <= last
        {
            return Err(format!(
                "time {} s is not after the previous setpoint's {last} s (time must increase \
                 strictly)",
                point.t
            ));
        }
        for (joint_idx, name) in self.joints.iter().enumerate() {
            let q = point.q.get(joint_idx).copied().unwrap_or(f64::NAN);
            let (lower, upper) = (
                self.limits.q_min_rad[joint_idx],
                self.limits.q_max_rad[joint_idx],
            );
            if !(q.is_finite() && q >= lower && q <= upper) {
                return Err(format!(
                    "joint {name}: position {q} rad outside the limits [{lower}, {upper}] rad"
                ));
            }
            if let Some(qd) = &point.qd {
                let qd = qd.get(joint_idx).copied().unwrap_or(f64::NAN);
                let limit = self.limits.qd_max_rad_s[joint_idx];
                if !(qd.is_finite() && qd.abs() <= limit) {
                    return Err(format!(
                        "joint {name}: velocity {qd} rad/s exceeds the limit {limit} rad/s"
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv_error(text: &str) -> String {
        TrajFile::parse(text, Format::Csv, 100)
            .expect_err("must be refused")
            .to_string()
    }

    fn json_error(text: &str) -> String {
        TrajFile::parse(text, Format::Json, 100)
            .expect_err("must be refused")
            .to_string()
    }

    #[test]
    fn csv_round_trips_with_and_without_velocity() {
        let text = "# a comment\nt,shoulder,elbow\n0,0.1,0.2\n\n0.5,0.15,-0.25\n";
        let file = TrajFile::parse(text, Format::Csv, 100).expect("valid");
        assert_eq!(file.joints, ["shoulder", "elbow"]);
        assert_eq!(file.points[1].q, [0.15, -0.25]);
        assert!(!file.has_velocity());
        let again = TrajFile::parse(&file.to_text(Format::Csv), Format::Csv, 100).expect("valid");
        assert_eq!(again, file);
        let text = "t,a,b,qd_a,qd_b\n0,1,2,0,0\n1,1.5,2.5,0.1,-0.1\n";
        let file = TrajFile::parse(text, Format::Csv, 100).expect("valid");
        assert_eq!(file.points[1].qd, Some(vec![0.1, -0.1]));
        assert_eq!(file.interpolation(), Interpolation::Quintic);
        let json = file.to_text(Format::Json);
        assert_eq!(
            TrajFile::parse(&json, Format::Json, 100).expect("valid"),
            file
        );
    }

    #[test]
    fn csv_errors_carry_line_and_column() {
        assert_eq!(
            csv_error("t,a,b\n0,1,2\n0.5,1,x2\n"),
            "line 3, column 7: `x2` is not a number"
        );
        assert_eq!(
            csv_error("t,a,b\n0,1,2\n0.5,1\n"),
            "line 3, column 6: 2 fields, the header has 3 columns"
        );
        assert_eq!(
            csv_error("t,a,b\n0,1,2,3\n"),
            "line 2, column 7: 4 fields, the header has 3 columns"
        );
        assert_eq!(
            csv_error("time,a\n0,1\n"),
            "line 1, column 1: the first column must be `t` (time, s), found `time`"
        );
        assert_eq!(
            csv_error("t,a,b,qd_a\n0,1,2,3\n"),
            "line 1, column 7: 1 velocity columns for 2 joints; give `qd_<name>` for every \
             joint or none"
        );
        assert_eq!(
            csv_error("t,a,b,qd_b,qd_a\n"),
            "line 1, column 7: expected `qd_a` here, found `qd_b`"
        );
        assert_eq!(
            csv_error("# header next\n\nt, a\n0, inf\n"),
            "line 4, column 4: `inf` is not a finite number"
        );
        assert_eq!(csv_error("t,a\n"), "line 2: no points after the header");
    }

    #[test]
    fn json_errors_carry_line_and_column() {
        assert_eq!(
            json_error(
                "{\n  \"joints\": [\"a\", \"b\"],\n  \"points\": [\n    {\"t\": 0, \"q\": [1, 2]},\n    {\"t\": 1, \"q\": [1]}\n  ]\n}\n"
            ),
            "line 5, column 22: point 1: `q` has 1 values, expected 2 (one per joint)"
        );
        assert_eq!(
            json_error("{\"joints\": [\"a\"],\n \"points\": [{\"t\": 0, \"q\": [1,]}]}"),
            "line 2, column 30: trailing comma"
        );
        assert_eq!(
            json_error("{\"joints\": [\"a\"], \"points\": [{\"t\": \"zero\", \"q\": [1]}]}"),
            "line 1, column 41: invalid type: string \"zero\", expected f64"
        );
        assert_eq!(
            json_error("{\"joint\": []}"),
            "line 1, column 8: unknown field `joint`, expected `joints` or `points`"
        );
    }

    #[test]
    fn check_uses_the_spline_validation() {
        let text = "t,shoulder,elbow\n0,0,0\n0.5,0.1,0.1\n0.5,0.2,0.2\n";
        let file = TrajFile::parse(text, Format::Csv, 100).expect("syntax is fine");
        let reject = file.check(&Limits::UNLIMITED).expect_err("time repeats");
        assert_eq!(
            reject.named(&file.joints).to_string(),
            "point 2: time 0.5 s is not after the previous point's 0.5 s (time must increase \
             strictly)"
        );
        assert_eq!(csv_point_line(text, 2), Some(4));
    }
}
