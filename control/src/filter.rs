//! First-order low-pass filter discretised with the measured period of every sample.

use core::f64::consts::PI;

/// `y += a (x - y)` with `a = dt / (dt + 1 / (2 pi fc))`: exact DC gain, no allocation, stable
/// for every positive `dt` (including a late cycle's long one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowPass {
    time_constant_s: f64,
    state: f64,
}

impl LowPass {
    /// A filter with the given cut-off (Hz); `None` passes the input through unchanged.
    pub fn new(cutoff_hz: Option<f64>) -> LowPass {
        let time_constant_s = match cutoff_hz {
            Some(cutoff_hz) if cutoff_hz > 0.0 => 1.0 / (2.0 * PI * cutoff_hz),
            _ => 0.0,
        };
        LowPass {
            time_constant_s,
            state: 0.0,
        }
    }

    /// Sets the output as if the input had been `value` forever (used for a bumpless start).
    pub fn reset(&mut self, value: f64) {
        self.state = value;
    }

    /// Filters one sample taken `dt_s` after the previous one.
    pub fn apply(&mut self, input: f64, dt_s: f64) -> f64 {
        if self.time_constant_s == 0.0 {
            self.state = input;
        } else {
            let gain = dt_s / (dt_s + self.time_constant_s);
            self.state += gain * (input - self.state);
        }
        self.state
    }

    /// The last output.
    pub fn value(&self) -> f64 {
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_through_without_cutoff() {
        let mut filter = LowPass::new(None);
        assert_eq!(filter.apply(3.5, 1e-3), 3.5);
        assert_eq!(filter.apply(-1.0, 1e-3), -1.0);
    }

    #[test]
    fn step_response_reaches_63_percent_after_one_time_constant() {
        let cutoff_hz = 10.0;
        let mut filter = LowPass::new(Some(cutoff_hz));
        let dt_s = 1e-5;
        let n_steps = (1.0 / (2.0 * PI * cutoff_hz) / dt_s).round() as usize;
        let mut output = 0.0;
        for _ in 0..n_steps {
            output = filter.apply(1.0, dt_s);
        }
        assert!(
            (output - (1.0 - (-1.0f64).exp())).abs() < 1e-3,
            "output {output}"
        );
    }

    #[test]
    fn reset_sets_steady_state() {
        let mut filter = LowPass::new(Some(50.0));
        filter.reset(2.0);
        assert_eq!(filter.apply(2.0, 1e-3), 2.0);
    }
}
