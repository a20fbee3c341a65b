//! The telemetry CSV, written and read in one place: the columns of `tdcim-plant-sim offline
//! --out` (`t_s`, then per joint q, qd, q_des, e, tau, hhat, eps), the daemon's per-cycle
//! columns after them, and a reader that maps columns by name. Used by the daemon's
//! `--telemetry-csv` and flight recorder, the client's `record`, the offline simulator and the
//! tests. Floats are written in Rust's shortest round-trip form, so equal runs give equal bytes
//! and a file reads back to the exact values.

use std::io::{self, Write};
use std::string::{String, ToString};
use std::vec::Vec;

use crate::TelemetryFrame;

/// Per-joint columns, in order; each is written as `<column>_<joint name>`.
pub const JOINT_COLUMNS: [&str; 7] = [
    "q_rad",
    "qd_rad_s",
    "q_des_rad",
    "e_rad",
    "tau_nm",
    "hhat_nm",
    "eps_rad_s2",
];

/// The daemon's columns after the per-joint ones (`--telemetry-csv`, the recorder's start).
pub const DAEMON_COLUMNS: [&str; 11] = [
    "cycle",
    "state",
    "fault_code",
    "flags",
    "sensor_seq",
    "wakeup_latency_ns",
    "sensor_wait_ns",
    "compute_ns",
    "overrun_count",
    "sensor_misses",
    "telemetry_drops",
];

/// The reference's columns.
pub const TRAJECTORY_COLUMNS: [&str; 2] = ["trajectory_id", "trajectory_time_s"];

/// Which columns follow the per-joint ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tail {
    /// None: the offline simulator's file.
    None,
    /// [`DAEMON_COLUMNS`]: the daemon's `--telemetry-csv`.
    Daemon,
    /// [`DAEMON_COLUMNS`] then [`TRAJECTORY_COLUMNS`]: the client's `record --out x.csv`.
    DaemonTrajectory,
}

/// Writes the header for `joint_names`, without the line end (a caller may add columns).
pub fn write_header(out: &mut dyn Write, joint_names: &[String], tail: Tail) -> io::Result<()> {
    write!(out, "t_s")?;
    for name in joint_names {
        for column in JOINT_COLUMNS {
            write!(out, ",{column}_{name}")?;
        }
    }
    let tail_columns: &[&str] = match tail {
        Tail::None => &[],
        Tail::Daemon | Tail::DaemonTrajectory => &DAEMON_COLUMNS,
    };
    for column in tail_columns {
        write!(out, ",{column}")?;
    }
    if tail == Tail::DaemonTrajectory {
        for column in TRAJECTORY_COLUMNS {
            write!(out, ",{column}")?;
        }
    }
    Ok(())
}

/// One joint's values in [`JOINT_COLUMNS`] order.
pub fn joint_values(frame: &TelemetryFrame, joint_idx: usize) -> [f64; 7] {
    [
        frame.q_rad[joint_idx],
        frame.qd_rad_s[joint_idx],
        frame.q_des_rad[joint_idx],
        frame.e_rad[joint_idx],
        frame.tau_nm[joint_idx],
        frame.hhat_nm[joint_idx],
        frame.eps[joint_idx],
    ]
}

/// Writes one joint's values, each after a comma.
pub fn write_joint_values(out: &mut dyn Write, values: &[f64; 7]) -> io::Result<()> {
    let [q, qd, q_des, e, tau, hhat, eps] = values;
    write!(out, ",{q},{qd},{q_des},{e},{tau},{hhat},{eps}")
}

/// Writes one frame as a row at time `t_s`, without the line end.
pub fn write_row(
    out: &mut dyn Write,
    t_s: f64,
    frame: &TelemetryFrame,
    n_joints: usize,
    tail: Tail,
) -> io::Result<()> {
    write!(out, "{t_s}")?;
    for joint_idx in 0..n_joints {
        write_joint_values(out, &joint_values(frame, joint_idx))?;
    }
    if tail == Tail::None {
        return Ok(());
    }
    write!(
        out,
        ",{},{},{},{},{},{},{},{},{},{},{}",
        frame.cycle,
        frame.state,
        frame.fault_code,
        frame.flags,
        frame.sensor_seq,
        frame.wakeup_latency_ns,
        frame.sensor_wait_ns,
        frame.compute_ns,
        frame.overrun_count,
        frame.sensor_misses,
        frame.telemetry_drops
    )?;
    if tail == Tail::DaemonTrajectory {
        write!(out, ",{},{}", frame.trajectory_id, frame.trajectory_time_s)?;
    }
    Ok(())
}

/// A cell that is not a number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NotANumber {
    /// 1-based line in the file.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
}

impl core::fmt::Display for NotANumber {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "line {}: column {} is not a number",
            self.line, self.column
        )
    }
}

impl std::error::Error for NotANumber {}

/// A CSV file as text columns, mapped by the header's names.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvTable {
    /// Column names (trimmed).
    pub header: Vec<String>,
    /// Rows, blank lines skipped; a last line without its line end is kept (a writer may be
    /// in the middle of it).
    pub rows: Vec<Vec<String>>,
    /// 1-based file line of each row.
    line_numbers: Vec<usize>,
}

impl CsvTable {
    /// Splits `text`: the first line is the header (an empty text has no header and no rows).
    pub fn parse(text: &str) -> CsvTable {
        let mut lines = text.lines().enumerate();
        let header = match lines.next() {
            Some((_, header)) => header
                .split(',')
                .map(|name| name.trim().to_string())
                .collect(),
            None => Vec::new(),
        };
        let mut rows = Vec::new();
        let mut line_numbers = Vec::new();
        for (line_idx, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            rows.push(line.split(',').map(str::to_string).collect());
            line_numbers.push(line_idx + 1);
        }
        CsvTable {
            header,
            rows,
            line_numbers,
        }
    }

    /// Index of the column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|column| column == name)
    }

    /// The joint names, from the `e_rad_<joint>` columns in file order.
    pub fn joint_names(&self) -> Vec<String> {
        self.header
            .iter()
            .filter_map(|name| name.strip_prefix("e_rad_").map(str::to_string))
            .collect()
    }

    /// Column `column` of every row as numbers; the first cell that is not one is the error.
    pub fn floats(&self, column: usize) -> Result<Vec<f64>, NotANumber> {
        self.rows
            .iter()
            .zip(&self.line_numbers)
            .map(|(row, &line)| {
                row.get(column)
                    .and_then(|cell| cell.trim().parse::<f64>().ok())
                    .ok_or(NotANumber {
                        line,
                        column: column + 1,
                    })
            })
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::vec;

    #[test]
    fn rows_read_back_by_name_bit_for_bit() {
        let names = vec!["a".to_string(), "b".to_string()];
        let mut frame = TelemetryFrame::new(2);
        frame.q_rad[1] = 0.1 + 0.2;
        frame.tau_nm[0] = -1e-300;
        frame.cycle = 7;
        frame.trajectory_id = 3;
        frame.trajectory_time_s = 1.5;
        for (tail, n_columns) in [
            (Tail::None, 15),
            (Tail::Daemon, 26),
            (Tail::DaemonTrajectory, 28),
        ] {
            let mut bytes = Vec::new();
            write_header(&mut bytes, &names, tail).unwrap();
            bytes.push(b'\n');
            write_row(&mut bytes, 0.25, &frame, 2, tail).unwrap();
            bytes.push(b'\n');
            let table = CsvTable::parse(core::str::from_utf8(&bytes).unwrap());
            assert_eq!(table.header.len(), n_columns);
            assert_eq!(table.rows[0].len(), n_columns);
            assert_eq!(table.joint_names(), ["a", "b"]);
            let q_b = table.floats(table.column("q_rad_b").unwrap()).unwrap();
            assert_eq!(q_b[0].to_bits(), (0.1f64 + 0.2).to_bits());
            let tau_a = table.floats(table.column("tau_nm_a").unwrap()).unwrap();
            assert_eq!(tau_a, [-1e-300]);
            assert_eq!(table.floats(0).unwrap(), [0.25]);
        }
        let table = CsvTable::parse("t_s,x\n1,2\n\n2,y\n");
        assert_eq!(
            table.floats(1).unwrap_err().to_string(),
            "line 4: column 2 is not a number"
        );
        assert!(CsvTable::parse("").header.is_empty());
    }
}
