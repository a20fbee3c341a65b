//! Fault injection for `tdcim-plant-sim serve --inject …` (a hidden test option): corrupt the
//! published sensor frames or push the plant with a disturbance torque from a given sensor
//! frame number (`SensorFrame::seq`, 1 for the first frame) on, so that process-level tests
//! can check the daemon's monitors against a known onset.
//!
//! - `nan-at-cycle=N`: frame N reports `q[0] = NaN` (the plant itself is untouched).
//! - `freeze-encoder-at=N[+D]`: frames N .. N+D (default D = 200) repeat the positions and
//!   velocities of frame N-1 bit for bit, as a stuck encoder or bridge would.
//! - `disturbance-nm=J:T@N[+D]`: T Nm are added to joint J's applied torque while frames N ..
//!   N+D (default D = 500) are the newest.
//! - `pause-at=N` (lockstep): the plant stops itself (`SIGSTOP`) just before it publishes
//!   frame N, so a test freezes the loop at a known cycle, acts, and resumes it (`SIGCONT`);
//!   the simulated clock does not move meanwhile, so the run is otherwise unchanged.

use tdcim_control::MAX_JOINTS;
use tdcim_shm_types::SensorFrame;

/// One injected fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Injection {
    /// Frame `at` reports a NaN position on joint 0.
    NanAt {
        /// Frame number.
        at: u64,
    },
    /// Frames `at .. at + frames` repeat frame `at - 1`'s positions and velocities.
    FreezeEncoder {
        /// First frozen frame.
        at: u64,
        /// Number of frozen frames.
        frames: u64,
    },
    /// A disturbance torque.
    Disturbance {
        /// Joint index.
        joint: usize,
        /// Torque, Nm.
        torque_nm: f64,
        /// First frame.
        at: u64,
        /// Number of frames.
        frames: u64,
    },
    /// The plant stops itself before publishing frame `at` (lockstep).
    PauseAt {
        /// Frame number.
        at: u64,
    },
}

fn number<T: std::str::FromStr>(text: &str, what: &str) -> Result<T, String> {
    text.trim()
        .parse()
        .map_err(|_| format!("{what}: `{text}` is not a valid number"))
}

fn at_and_length(text: &str, default_length: u64) -> Result<(u64, u64), String> {
    match text.split_once('+') {
        Some((at, length)) => Ok((number(at, "frame")?, number(length, "length")?)),
        None => Ok((number(text, "frame")?, default_length)),
    }
}

impl Injection {
    /// Parses one `--inject` value (see the module documentation).
    pub fn parse(text: &str) -> Result<Injection, String> {
        let (kind, value) = text
            .split_once('=')
            .ok_or_else(|| format!("--inject `{text}`: expected KIND=VALUE"))?;
        match kind.trim() {
            "nan-at-cycle" => Ok(Injection::NanAt {
                at: number(value, "nan-at-cycle")?,
            }),
            "freeze-encoder-at" => {
                let (at, frames) = at_and_length(value, 200)?;
                Ok(Injection::FreezeEncoder { at, frames })
            }
            "disturbance-nm" => {
                let (joint, rest) = value
                    .split_once(':')
                    .ok_or_else(|| format!("disturbance-nm `{value}`: expected J:T@N[+D]"))?;
                let (torque, at) = rest
                    .split_once('@')
                    .ok_or_else(|| format!("disturbance-nm `{value}`: expected J:T@N[+D]"))?;
                let joint: usize = number(joint, "joint")?;
                if joint >= MAX_JOINTS {
                    return Err(format!("disturbance-nm: joint {joint} >= {MAX_JOINTS}"));
                }
                let torque_nm: f64 = number(torque, "torque")?;
                if !torque_nm.is_finite() {
                    return Err("disturbance-nm: the torque must be finite".into());
                }
                let (at, frames) = at_and_length(at, 500)?;
                Ok(Injection::Disturbance {
                    joint,
                    torque_nm,
                    at,
                    frames,
                })
            }
            "pause-at" => Ok(Injection::PauseAt {
                at: number(value, "pause-at")?,
            }),
            other => Err(format!(
                "--inject `{other}` is unknown, expected nan-at-cycle, freeze-encoder-at, \
                 disturbance-nm or pause-at"
            )),
        }
    }
}

/// Applies the injections to the frames and torques of one `serve` run.
#[derive(Clone, Debug, Default)]
pub struct Injector {
    injections: Vec<Injection>,
    previous_q: [f64; MAX_JOINTS],
    previous_qd: [f64; MAX_JOINTS],
    frozen: Option<([f64; MAX_JOINTS], [f64; MAX_JOINTS])>,
}

impl Injector {
    /// From the parsed `--inject` values.
    pub fn new(injections: Vec<Injection>) -> Injector {
        Injector {
            injections,
            ..Injector::default()
        }
    }

    /// Corrupts a freshly filled frame (its `seq` already set) as injected.
    pub fn sensor(&mut self, frame: &mut SensorFrame) {
        let seq = frame.seq;
        let (real_q, real_qd) = (frame.q_rad, frame.qd_rad_s);
        for injection in &self.injections {
            match *injection {
                Injection::NanAt { at } if seq == at => frame.q_rad[0] = f64::NAN,
                Injection::FreezeEncoder { at, frames } if seq >= at && seq < at + frames => {
                    let (q, qd) = *self
                        .frozen
                        .get_or_insert((self.previous_q, self.previous_qd));
                    frame.q_rad = q;
                    frame.qd_rad_s = qd;
                }
                _ => {}
            }
        }
        self.previous_q = real_q;
        self.previous_qd = real_qd;
    }

    /// Whether the plant pauses before publishing frame `seq` (`pause-at`).
    pub fn pauses_before(&self, seq: u64) -> bool {
        self.injections
            .iter()
            .any(|injection| matches!(*injection, Injection::PauseAt { at } if at == seq))
    }

    /// The torque to apply while frame `seq` is the newest.
    pub fn torque(&self, seq: u64, tau_nm: &[f64; MAX_JOINTS]) -> [f64; MAX_JOINTS] {
        let mut out = *tau_nm;
        for injection in &self.injections {
            if let Injection::Disturbance {
                joint,
                torque_nm,
                at,
                frames,
            } = *injection
                && seq >= at
                && seq < at + frames
            {
                out[joint] += torque_nm;
            }
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind_and_rejects_garbage() {
        assert_eq!(
            Injection::parse("nan-at-cycle=7"),
            Ok(Injection::NanAt { at: 7 })
        );
        assert_eq!(
            Injection::parse("freeze-encoder-at=10+3"),
            Ok(Injection::FreezeEncoder { at: 10, frames: 3 })
        );
        assert_eq!(
            Injection::parse("disturbance-nm=1:-2.5@100"),
            Ok(Injection::Disturbance {
                joint: 1,
                torque_nm: -2.5,
                at: 100,
                frames: 500
            })
        );
        assert_eq!(
            Injection::parse("pause-at=1500"),
            Ok(Injection::PauseAt { at: 1500 })
        );
        for bad in [
            "",
            "x=1",
            "pause-at=-1",
            "nan-at-cycle=a",
            "disturbance-nm=1:2",
            "disturbance-nm=99:1@1",
        ] {
            assert!(Injection::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn freeze_repeats_the_previous_frame_and_nan_hits_one_frame() {
        let mut injector = Injector::new(vec![
            Injection::FreezeEncoder { at: 3, frames: 2 },
            Injection::NanAt { at: 6 },
        ]);
        let mut seen = Vec::new();
        for seq in 1..=6u64 {
            let mut frame = SensorFrame::new(1);
            frame.seq = seq;
            frame.q_rad[0] = seq as f64;
            injector.sensor(&mut frame);
            seen.push(frame.q_rad[0]);
        }
        assert_eq!(&seen[..5], &[1.0, 2.0, 2.0, 2.0, 5.0]);
        assert!(seen[5].is_nan());
        let injector = Injector::new(vec![Injection::Disturbance {
            joint: 0,
            torque_nm: 3.0,
            at: 2,
            frames: 1,
        }]);
        assert_eq!(injector.torque(1, &[1.0; MAX_JOINTS])[0], 1.0);
        assert_eq!(injector.torque(2, &[1.0; MAX_JOINTS])[0], 4.0);
        assert_eq!(injector.torque(3, &[1.0; MAX_JOINTS])[0], 1.0);
    }
}
