//! `plot`: the paper's figures from recordings (`record`'s MCAP or CSV) and run CSVs
//! (`tdcim-plant-sim offline --out`):
//! tracking error per joint vs time, torque vs time, and for a 2-joint SCARA the XY path
//! (forward kinematics) and the Cartesian tracking error. Several runs overlay for comparison.

use std::ops::Range;
use std::path::Path;

use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use tdcim_control::trajectory::PlanarArm2;
use tdcim_shm_types::telemetry_csv::CsvTable;

use crate::exit::fail_rejected;
use crate::telemetry::{MCAP_JOINT_NAMES_KEY, MCAP_TOPIC};

/// The first bytes of every MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// One run read from a CSV file.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// Legend label.
    pub label: String,
    /// Joint names found in the header (`e_rad_<name>` columns).
    pub joints: Vec<String>,
    /// Time (s).
    pub t_s: Vec<f64>,
    /// Per joint: measured position (rad).
    pub q_rad: Vec<Vec<f64>>,
    /// Per joint: desired position (rad).
    pub q_des_rad: Vec<Vec<f64>>,
    /// Per joint: tracking error (rad).
    pub e_rad: Vec<Vec<f64>>,
    /// Per joint: torque (Nm).
    pub tau_nm: Vec<Vec<f64>>,
}

impl Run {
    /// Reads a run: an MCAP file that `record --out x.mcap` wrote (recognised by its magic
    /// bytes), or a run CSV (header `t_s,...`, per joint `q_rad_<j>`, `q_des_rad_<j>`,
    /// `e_rad_<j>`, `tau_nm_<j>`).
    pub fn read(path: &Path, label: &str) -> anyhow::Result<Run> {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let parsed = if bytes.starts_with(MCAP_MAGIC) {
            Run::parse_mcap(&bytes, label)
        } else {
            match std::str::from_utf8(&bytes) {
                Ok(text) => Run::parse(text, label),
                Err(error) => Err(format!(
                    "neither an MCAP file nor a run CSV (byte {} is not UTF-8 text)",
                    error.valid_up_to() + 1
                )),
            }
        };
        parsed.map_err(|error| fail_rejected(format!("{}: {error}", path.display())))
    }

    /// Parses an MCAP recording: the `/tdcim/telemetry` messages (JSON), joints in the order
    /// of the channel's `joint_names` metadata.
    pub fn parse_mcap(bytes: &[u8], label: &str) -> Result<Run, String> {
        let messages = mcap::MessageStream::new(bytes).map_err(|error| format!("MCAP: {error}"))?;
        let mut run: Option<Run> = None;
        for (message_idx, message) in messages.enumerate() {
            let message = message.map_err(|error| format!("MCAP: {error}"))?;
            if message.channel.topic != MCAP_TOPIC {
                continue;
            }
            let run = match &mut run {
                Some(run) => run,
                None => {
                    let names = message.channel.metadata.get(MCAP_JOINT_NAMES_KEY).ok_or(
                        format!(
                            "channel {MCAP_TOPIC} has no `{MCAP_JOINT_NAMES_KEY}` metadata (the \
                             joint order): recorded by an older tdcim-client?"
                        ),
                    )?;
                    let joints: Vec<String> = serde_json::from_str(names).map_err(|error| {
                        format!("channel metadata `{MCAP_JOINT_NAMES_KEY}`: {error}")
                    })?;
                    if joints.is_empty() {
                        return Err(format!(
                            "channel metadata `{MCAP_JOINT_NAMES_KEY}` is empty"
                        ));
                    }
                    run.insert(Run::empty(label, joints))
                }
            };
            let value: serde_json::Value = serde_json::from_slice(&message.data)
                .map_err(|error| format!("message {}: {error}", message_idx + 1))?;
            let number = |value: &serde_json::Value, what: &str| -> Result<f64, String> {
                value.as_f64().ok_or(format!(
                    "message {}: `{what}` is not a number",
                    message_idx + 1
                ))
            };
            run.t_s.push(number(&value["t_s"], "t_s")?);
            for (joint_idx, name) in run.joints.iter().enumerate() {
                let joint = &value["joints"][name.as_str()];
                run.q_rad[joint_idx].push(number(&joint["q_rad"], &format!("{name}.q_rad"))?);
                run.q_des_rad[joint_idx]
                    .push(number(&joint["q_des_rad"], &format!("{name}.q_des_rad"))?);
                run.e_rad[joint_idx].push(number(&joint["e_rad"], &format!("{name}.e_rad"))?);
                run.tau_nm[joint_idx].push(number(&joint["tau_nm"], &format!("{name}.tau_nm"))?);
            }
        }
        match run {
            Some(run) => Ok(run),
            None => Err(format!("no {MCAP_TOPIC} messages")),
        }
    }

    fn empty(label: &str, joints: Vec<String>) -> Run {
        let n_joints = joints.len();
        Run {
            label: label.to_string(),
            joints,
            t_s: Vec::new(),
            q_rad: vec![Vec::new(); n_joints],
            q_des_rad: vec![Vec::new(); n_joints],
            e_rad: vec![Vec::new(); n_joints],
            tau_nm: vec![Vec::new(); n_joints],
        }
    }

    /// Parses CSV text.
    pub fn parse(text: &str, label: &str) -> Result<Run, String> {
        let table = CsvTable::parse(text);
        if table.header.is_empty() {
            return Err("empty file".into());
        }
        let t_column = table
            .column("t_s")
            .ok_or("no `t_s` column: is this a run CSV (record --out run.csv, or plant-sim offline --out)?")?;
        let joints = table.joint_names();
        if joints.is_empty() {
            return Err("no `e_rad_<joint>` columns".into());
        }
        let column_of = |prefix: &str, joint: &str| -> Result<usize, String> {
            table
                .column(&format!("{prefix}_{joint}"))
                .ok_or(format!("no `{prefix}_{joint}` column"))
        };
        let mut picks = vec![t_column];
        for joint in &joints {
            for prefix in ["q_rad", "q_des_rad", "e_rad", "tau_nm"] {
                picks.push(column_of(prefix, joint)?);
            }
        }
        // The first bad cell in reading order (line, then column as picked) is the error.
        let mut columns = Vec::with_capacity(picks.len());
        let mut first_bad: Option<(usize, usize, String)> = None;
        for (pick_idx, &column) in picks.iter().enumerate() {
            match table.floats(column) {
                Ok(values) => columns.push(values),
                Err(error) => {
                    if first_bad
                        .as_ref()
                        .is_none_or(|(line, _, _)| error.line < *line)
                    {
                        first_bad = Some((error.line, pick_idx, error.to_string()));
                    }
                    columns.push(Vec::new());
                }
            }
        }
        if let Some((_, _, message)) = first_bad {
            return Err(message);
        }
        let mut columns = columns.into_iter();
        let t_s = columns.next().unwrap_or_default();
        if t_s.is_empty() {
            return Err("no rows after the header".into());
        }
        let mut run = Run {
            label: label.to_string(),
            joints,
            t_s,
            q_rad: Vec::new(),
            q_des_rad: Vec::new(),
            e_rad: Vec::new(),
            tau_nm: Vec::new(),
        };
        for _ in 0..run.joints.len() {
            run.q_rad.push(columns.next().unwrap_or_default());
            run.q_des_rad.push(columns.next().unwrap_or_default());
            run.e_rad.push(columns.next().unwrap_or_default());
            run.tau_nm.push(columns.next().unwrap_or_default());
        }
        Ok(run)
    }

    /// Largest `|e|` per joint (deg).
    pub fn max_abs_error_deg(&self) -> Vec<f64> {
        self.e_rad
            .iter()
            .map(|values| {
                values
                    .iter()
                    .fold(0.0f64, |max, e| max.max(e.abs()))
                    .to_degrees()
            })
            .collect()
    }
}

/// Options of the figure.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotOptions {
    /// Figure title.
    pub title: String,
    /// Link lengths for the XY path (m).
    pub links_m: [f64; 2],
    /// Whether to draw the XY panels (2-joint runs only).
    pub xy: bool,
    /// Size in pixels.
    pub size_px: (u32, u32),
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn plot_error<E: std::error::Error + Send + Sync + 'static>(
    error: DrawingAreaErrorKind<E>,
) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {error}")
}

fn padded(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for value in values.filter(|value| value.is_finite()) {
        lo = lo.min(value);
        hi = hi.max(value);
    }
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let span = (hi - lo).max(1e-12 * (1.0 + lo.abs()));
    (lo - 0.06 * span)..(hi + 0.06 * span)
}

/// Writes the figure for `runs` to `out` (PNG).
pub fn plot(runs: &[Run], options: &PlotOptions, out: &Path) -> anyhow::Result<()> {
    if runs.is_empty() {
        bail!("nothing to plot");
    }
    let n_joints = runs[0].joints.len();
    let xy = options.xy && n_joints == 2 && runs.iter().all(|run| run.joints.len() == 2);
    let root = BitMapBackend::new(out, options.size_px).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let root = root
        .titled(&options.title, ("sans-serif", 30))
        .map_err(plot_error)?;
    let (left, right) = if xy {
        let (left, right) = root.split_horizontally((options.size_px.0 as f64 * 0.58) as u32);
        (left, Some(right))
    } else {
        (root.clone(), None)
    };
    let halves = left.split_evenly((2, 1));
    draw_time_series(
        &halves[0],
        runs,
        "Tracking error per joint",
        "tracking error e (deg)",
        |run, joint| run.e_rad[joint].iter().map(|e| e.to_degrees()).collect(),
    )?;
    draw_time_series(
        &halves[1],
        runs,
        "Joint torque",
        "torque tau (Nm)",
        |run, joint| run.tau_nm[joint].clone(),
    )?;
    if let Some(right) = right {
        let arm = PlanarArm2 {
            link1_m: options.links_m[0],
            link2_m: options.links_m[1],
        };
        let halves = right.split_evenly((2, 1));
        draw_xy(&halves[0], runs, &arm)?;
        draw_cartesian_error(&halves[1], runs, &arm)?;
    }
    root.present()
        .map_err(plot_error)
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

fn series_label(runs: &[Run], run: &Run, joint: usize) -> String {
    if runs.len() == 1 {
        run.joints[joint].clone()
    } else {
        format!("{} {}", run.label, run.joints[joint])
    }
}

fn draw_time_series(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    runs: &[Run],
    caption: &str,
    y_desc: &str,
    values_of: impl Fn(&Run, usize) -> Vec<f64>,
) -> anyhow::Result<()> {
    let mut all: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for run in runs {
        for joint in 0..run.joints.len() {
            let values = values_of(run, joint);
            let points = run.t_s.iter().copied().zip(values).collect();
            all.push((series_label(runs, run, joint), points));
        }
    }
    let x_range = padded(
        all.iter()
            .flat_map(|(_, points)| points.iter().map(|p| p.0)),
    );
    let x_range = x_range.start.max(0.0).min(x_range.end)..x_range.end;
    let y_range = padded(
        all.iter()
            .flat_map(|(_, points)| points.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(85)
        .build_cartesian_2d(x_range, y_range)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("time t (s)")
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .y_label_formatter(&|value| format_tick(*value))
        .draw()
        .map_err(plot_error)?;
    for (idx, (label, points)) in all.into_iter().enumerate() {
        let color = PALETTE[idx % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(plot_error)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(plot_error)?;
    Ok(())
}

fn format_tick(value: f64) -> String {
    // Axis steps are never this fine; such a value is a rounding residue of 0.
    if value.abs() < 1e-12 {
        "0".into()
    } else if value.abs() < 1e-2 || value.abs() >= 1e4 {
        format!("{value:.1e}")
    } else {
        format!("{value:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

fn tip_mm(arm: &PlanarArm2, q0: f64, q1: f64) -> (f64, f64) {
    let tip = arm.forward([q0, q1]);
    (tip[0] * 1e3, tip[1] * 1e3)
}

fn draw_xy(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    runs: &[Run],
    arm: &PlanarArm2,
) -> anyhow::Result<()> {
    let desired: Vec<(f64, f64)> = (0..runs[0].t_s.len())
        .map(|i| tip_mm(arm, runs[0].q_des_rad[0][i], runs[0].q_des_rad[1][i]))
        .collect();
    let actual: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|run| {
            (0..run.t_s.len())
                .map(|i| tip_mm(arm, run.q_rad[0][i], run.q_rad[1][i]))
                .collect()
        })
        .collect();
    let x_range = padded(desired.iter().chain(actual.iter().flatten()).map(|p| p.0));
    let y_range = padded(desired.iter().chain(actual.iter().flatten()).map(|p| p.1));
    // Equal scales on both axes, so a circle looks round.
    let (width_px, height_px) = area.dim_in_pixel();
    let plot_w = (width_px as f64 - 100.0).max(10.0);
    let plot_h = (height_px as f64 - 100.0).max(10.0);
    let mm_per_px =
        ((x_range.end - x_range.start) / plot_w).max((y_range.end - y_range.start) / plot_h);
    let centre = (
        0.5 * (x_range.start + x_range.end),
        0.5 * (y_range.start + y_range.end),
    );
    let x_range = (centre.0 - 0.5 * mm_per_px * plot_w)..(centre.0 + 0.5 * mm_per_px * plot_w);
    let y_range = (centre.1 - 0.5 * mm_per_px * plot_h)..(centre.1 + 0.5 * mm_per_px * plot_h);
    let mut chart = ChartBuilder::on(area)
        .caption("Tool path (forward kinematics)", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range, y_range)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("x (mm)")
        .y_desc("y (mm)")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()
        .map_err(plot_error)?;
    let gray = RGBColor(120, 120, 120);
    chart
        .draw_series(LineSeries::new(desired, gray.stroke_width(5)))
        .map_err(plot_error)?
        .label("desired")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], gray.stroke_width(5)));
    for (idx, (run, points)) in runs.iter().zip(actual).enumerate() {
        let color = PALETTE[(idx * 2) % PALETTE.len()];
        let label = if runs.len() == 1 {
            "measured".to_string()
        } else {
            format!("{} measured", run.label)
        };
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(plot_error)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(plot_error)?;
    Ok(())
}

fn draw_cartesian_error(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    runs: &[Run],
    arm: &PlanarArm2,
) -> anyhow::Result<()> {
    let series: Vec<(String, Vec<(f64, f64)>)> = runs
        .iter()
        .map(|run| {
            let points = (0..run.t_s.len())
                .map(|i| {
                    let desired = tip_mm(arm, run.q_des_rad[0][i], run.q_des_rad[1][i]);
                    let actual = tip_mm(arm, run.q_rad[0][i], run.q_rad[1][i]);
                    let error_um = (desired.0 - actual.0).hypot(desired.1 - actual.1) * 1e3;
                    (run.t_s[i], error_um)
                })
                .collect();
            (run.label.clone(), points)
        })
        .collect();
    let x_range = padded(series.iter().flat_map(|(_, p)| p.iter().map(|p| p.0)));
    let x_range = x_range.start.max(0.0).min(x_range.end)..x_range.end;
    let y_max = padded(series.iter().flat_map(|(_, p)| p.iter().map(|p| p.1))).end;
    let mut chart = ChartBuilder::on(area)
        .caption("Cartesian tracking error", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range, 0.0..y_max.max(1e-9))
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("time t (s)")
        .y_desc("|x_des - x| (um)")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .y_label_formatter(&|value| format_tick(*value))
        .draw()
        .map_err(plot_error)?;
    for (idx, (label, points)) in series.into_iter().enumerate() {
        let color = PALETTE[(idx * 2) % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(plot_error)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
    }
    if runs.len() > 1 {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(plot_error)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::{CsvSink, FrameSink, GapCounter, McapSink, Topics};
    use tdcim_shm_types::TelemetryFrame;

    /// Frames as the daemon sends them: joint values that differ per joint and cycle.
    fn frames(n_joints: usize) -> Vec<TelemetryFrame> {
        (0..5u64)
            .map(|cycle| {
                let mut frame = TelemetryFrame::zeroed();
                frame.header.n_joints = n_joints as u16;
                frame.cycle = 100 + cycle;
                frame.monotonic_ns = 7_000_000_000 + cycle * 1_000_000;
                for joint in 0..n_joints {
                    let x = cycle as f64 * 0.1 + joint as f64;
                    frame.q_rad[joint] = x;
                    frame.q_des_rad[joint] = x + 1e-3;
                    frame.e_rad[joint] = 1e-3 * (joint as f64 + 1.0);
                    frame.tau_nm[joint] = -x / 3.0;
                }
                frame
            })
            .collect()
    }

    fn record(sink: &mut dyn FrameSink, frames: &[TelemetryFrame]) {
        for frame in frames {
            sink.write(frame).expect("write");
        }
    }

    #[test]
    fn plot_reads_what_record_writes_in_mcap_as_in_csv_in_the_daemons_joint_order() {
        // "shoulder" after "elbow" alphabetically: the order must come from the daemon.
        let names = vec!["shoulder".to_string(), "elbow".to_string()];
        let frames = frames(2);
        let mut mcap_bytes = std::io::Cursor::new(Vec::new());
        let mut mcap =
            Box::new(McapSink::new(&mut mcap_bytes, Topics::new(&names, None)).expect("mcap"));
        record(mcap.as_mut(), &frames);
        mcap.finish(&GapCounter::default()).expect("finish");
        let mut csv_bytes = Vec::new();
        let mut csv = Box::new(CsvSink::new(&mut csv_bytes, &names).expect("csv"));
        record(csv.as_mut(), &frames);
        csv.finish(&GapCounter::default()).expect("finish");
        let mcap_bytes = mcap_bytes.into_inner();
        assert!(mcap_bytes.starts_with(MCAP_MAGIC));
        let from_mcap = Run::parse_mcap(&mcap_bytes, "r").expect("mcap parses");
        let from_csv =
            Run::parse(std::str::from_utf8(&csv_bytes).expect("utf-8"), "r").expect("csv parses");
        assert_eq!(from_mcap, from_csv);
        assert_eq!(from_mcap.joints, names);
        assert_eq!(from_mcap.t_s.len(), 5);
        assert_eq!(from_mcap.q_rad[1][3], 1.3);
        assert_eq!(from_mcap.e_rad, [[1e-3; 5], [2e-3; 5]]);
        // Through the file path as `plot r.mcap` reads it.
        let path = std::env::temp_dir().join(format!("tdcim-plot-{}.mcap", std::process::id()));
        std::fs::write(&path, &mcap_bytes).expect("write");
        let from_file = Run::read(&path, "r").expect("read");
        std::fs::remove_file(&path).expect("remove");
        assert_eq!(from_file, from_mcap);
    }

    #[test]
    fn a_broken_or_foreign_file_is_refused_with_the_reason() {
        let error = Run::parse_mcap(b"\x89MCAP0\r\n\x01\x02", "r").expect_err("truncated");
        assert!(error.starts_with("MCAP: "), "{error}");
        let path = std::env::temp_dir().join(format!("tdcim-plot-{}.bin", std::process::id()));
        std::fs::write(&path, b"t_s\xff\xfe").expect("write");
        let error = Run::read(&path, "r").expect_err("not UTF-8").to_string();
        std::fs::remove_file(&path).expect("remove");
        assert!(
            error.ends_with("neither an MCAP file nor a run CSV (byte 4 is not UTF-8 text)"),
            "{error}"
        );
    }

    #[test]
    fn parses_the_offline_columns() {
        let text = "t_s,q_rad_a,qd_rad_s_a,q_des_rad_a,e_rad_a,tau_nm_a,hhat_nm_a,eps_rad_s2_a\n\
                    0,0.1,0,0.1,0,0,0,0\n0.001,0.1,0,0.1015,0.0015,2.5,0,0\n";
        let run = Run::parse(text, "x").expect("valid");
        assert_eq!(run.joints, ["a"]);
        assert_eq!(run.tau_nm[0], [0.0, 2.5]);
        assert!((run.max_abs_error_deg()[0] - 0.0015f64.to_degrees()).abs() < 1e-15);
        assert_eq!(
            Run::parse("t_s,e_rad_a\n0,0\n", "x"),
            Err("no `q_rad_a` column".to_string())
        );
    }
}
