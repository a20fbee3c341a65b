//! Bus-load arithmetic for the cyclic CST traffic on a classic CAN bus with 11-bit ids.
//!
//! Bits per frame including the 3-bit intermission: nominal `47 + 8n`; worst case with
//! bit stuffing `47 + 8n + ⌊(34 + 8n − 1)/4⌋` (stuffing covers SOF..CRC, 34 + 8n bits).
//! Per cycle: one SYNC plus each axis's RPDOs and TPDOs. The default budget is
//! [`DEFAULT_LOAD_BUDGET`] = 75 % of capacity (worst case): the remaining quarter is for
//! heartbeats, EMCY, SDO traffic, error frames with retransmission and sender jitter.

use core::fmt;

use crate::pdo::{CST_RPDO1_BYTES, CST_TPDO1_BYTES, CST_TPDO2_BYTES};

/// The default worst-case load budget: 75 % of bus capacity.
pub const DEFAULT_LOAD_BUDGET: f64 = 0.75;
/// Largest number of distinct cyclic frames per axis a [`BusLoadInput`] describes.
pub const MAX_FRAMES_PER_AXIS: usize = 8;

/// Nominal bits of a standard data frame with `payload_bytes` bytes (no stuffing).
pub const fn frame_bits_nominal(payload_bytes: u8) -> u32 {
    47 + 8 * payload_bytes as u32
}

/// Worst-case bits of a standard data frame with `payload_bytes` bytes, with stuffing.
pub const fn frame_bits_worst_case(payload_bytes: u8) -> u32 {
    let n_bits = 8 * payload_bytes as u32;
    47 + n_bits + (34 + n_bits - 1) / 4
}

/// Why a bus-load input was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BusLoadError {
    /// Bitrate, loop rate or budget is zero / out of range.
    InvalidRate,
    /// A payload over 8 bytes.
    PayloadTooLong(u8),
    /// More per-axis frames than [`MAX_FRAMES_PER_AXIS`].
    TooManyFrames,
    /// The worst-case load exceeds the budget.
    OverBudget {
        /// Worst-case load fraction (1.0 = 100 %).
        load_fraction: f64,
        /// The budget fraction.
        budget_fraction: f64,
        /// Most axes that fit the budget with this traffic.
        max_axes: u32,
    },
}

impl fmt::Display for BusLoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BusLoadError::InvalidRate => {
                f.write_str("bitrate and loop rate must be > 0 and the budget in (0, 1]")
            }
            BusLoadError::PayloadTooLong(len) => write!(f, "payload of {len} bytes exceeds 8"),
            BusLoadError::TooManyFrames => {
                write!(f, "more than {MAX_FRAMES_PER_AXIS} frames per axis")
            }
            BusLoadError::OverBudget {
                load_fraction,
                budget_fraction,
                max_axes,
            } => write!(
                f,
                "worst-case bus load {:.1} % exceeds the budget of {:.1} % (at most {max_axes} axes fit)",
                load_fraction * 100.0,
                budget_fraction * 100.0
            ),
        }
    }
}

impl std::error::Error for BusLoadError {}

/// One cyclic frame sent once per cycle per axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PerAxisFrame {
    /// Name shown in the breakdown, e.g. `"RPDO1"`.
    pub name: &'static str,
    /// Payload length in bytes.
    pub payload_bytes: u8,
}

/// Description of the cyclic traffic on one bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BusLoadInput {
    n_axes: u32,
    bitrate_bps: u32,
    loop_rate_hz: u32,
    sync_payload_bytes: u8,
    frames: [PerAxisFrame; MAX_FRAMES_PER_AXIS],
    n_frames: usize,
}

impl BusLoadInput {
    /// Traffic with only a SYNC (0 bytes) and no per-axis frames yet.
    pub fn new(n_axes: u32, bitrate_bps: u32, loop_rate_hz: u32) -> Self {
        Self {
            n_axes,
            bitrate_bps,
            loop_rate_hz,
            sync_payload_bytes: 0,
            frames: [PerAxisFrame {
                name: "",
                payload_bytes: 0,
            }; MAX_FRAMES_PER_AXIS],
            n_frames: 0,
        }
    }

    /// tdcim's CST layout: SYNC, RPDO1 (4 B), TPDO1 (8 B) and optionally TPDO2 (4 B).
    pub fn cst(n_axes: u32, bitrate_bps: u32, loop_rate_hz: u32, velocity_tpdo: bool) -> Self {
        let mut input = Self::new(n_axes, bitrate_bps, loop_rate_hz);
        input.frames[0] = PerAxisFrame {
            name: "RPDO1",
            payload_bytes: CST_RPDO1_BYTES,
        };
        input.frames[1] = PerAxisFrame {
            name: "TPDO1",
            payload_bytes: CST_TPDO1_BYTES,
        };
        input.n_frames = 2;
        if velocity_tpdo {
            input.frames[2] = PerAxisFrame {
                name: "TPDO2",
                payload_bytes: CST_TPDO2_BYTES,
            };
            input.n_frames = 3;
        }
        input
    }

    /// Adds a per-axis frame.
    pub fn with_frame(
        mut self,
        name: &'static str,
        payload_bytes: u8,
    ) -> Result<Self, BusLoadError> {
        if payload_bytes > 8 {
            return Err(BusLoadError::PayloadTooLong(payload_bytes));
        }
        let slot = self
            .frames
            .get_mut(self.n_frames)
            .ok_or(BusLoadError::TooManyFrames)?;
        *slot = PerAxisFrame {
            name,
            payload_bytes,
        };
        self.n_frames += 1;
        Ok(self)
    }

    /// Sets the SYNC payload (1 with a counter).
    pub fn with_sync_payload(mut self, payload_bytes: u8) -> Result<Self, BusLoadError> {
        if payload_bytes > 8 {
            return Err(BusLoadError::PayloadTooLong(payload_bytes));
        }
        self.sync_payload_bytes = payload_bytes;
        Ok(self)
    }

    /// The per-axis frames.
    pub fn frames(&self) -> &[PerAxisFrame] {
        &self.frames[..self.n_frames]
    }

    /// Computes the load.
    pub fn compute(&self) -> Result<BusLoad, BusLoadError> {
        if self.bitrate_bps == 0 || self.loop_rate_hz == 0 {
            return Err(BusLoadError::InvalidRate);
        }
        let sync_bits = frame_bits_worst_case(self.sync_payload_bytes);
        let per_axis_bits: u32 = self
            .frames()
            .iter()
            .map(|f| frame_bits_worst_case(f.payload_bytes))
            .sum();
        let per_axis_bits_nominal: u32 = self
            .frames()
            .iter()
            .map(|f| frame_bits_nominal(f.payload_bytes))
            .sum();
        let total_bits_per_cycle =
            u64::from(sync_bits) + u64::from(per_axis_bits) * u64::from(self.n_axes);
        let nominal_bits_per_cycle = u64::from(frame_bits_nominal(self.sync_payload_bytes))
            + u64::from(per_axis_bits_nominal) * u64::from(self.n_axes);
        let capacity_bits_per_cycle = f64::from(self.bitrate_bps) / f64::from(self.loop_rate_hz);
        Ok(BusLoad {
            input: *self,
            sync_bits,
            per_axis_bits,
            total_bits_per_cycle,
            nominal_bits_per_cycle,
            capacity_bits_per_cycle,
        })
    }

    /// Computes the load and refuses it if the worst case exceeds `budget_fraction`
    /// of capacity (use [`DEFAULT_LOAD_BUDGET`] unless there is a reason not to).
    pub fn check(&self, budget_fraction: f64) -> Result<BusLoad, BusLoadError> {
        let load = self.compute()?;
        load.check(budget_fraction)?;
        Ok(load)
    }
}

/// Computed worst-case bus load; `Display` prints the arithmetic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusLoad {
    input: BusLoadInput,
    sync_bits: u32,
    per_axis_bits: u32,
    total_bits_per_cycle: u64,
    nominal_bits_per_cycle: u64,
    capacity_bits_per_cycle: f64,
}

impl BusLoad {
    /// Worst-case bits of the SYNC frame.
    pub fn sync_bits(&self) -> u32 {
        self.sync_bits
    }
    /// Worst-case bits per axis per cycle.
    pub fn per_axis_bits(&self) -> u32 {
        self.per_axis_bits
    }
    /// Worst-case bits per cycle, all axes.
    pub fn total_bits_per_cycle(&self) -> u64 {
        self.total_bits_per_cycle
    }
    /// Nominal (unstuffed) bits per cycle.
    pub fn nominal_bits_per_cycle(&self) -> u64 {
        self.nominal_bits_per_cycle
    }
    /// Bits the bus carries per cycle: bitrate / loop rate.
    pub fn capacity_bits_per_cycle(&self) -> f64 {
        self.capacity_bits_per_cycle
    }
    /// Worst-case load fraction (1.0 = 100 %).
    pub fn load_fraction(&self) -> f64 {
        self.total_bits_per_cycle as f64 / self.capacity_bits_per_cycle
    }
    /// Nominal load fraction.
    pub fn nominal_load_fraction(&self) -> f64 {
        self.nominal_bits_per_cycle as f64 / self.capacity_bits_per_cycle
    }
    /// Most axes with this per-axis traffic that fit within `budget_fraction`.
    pub fn max_axes(&self, budget_fraction: f64) -> u32 {
        let budget_bits =
            budget_fraction * self.capacity_bits_per_cycle - f64::from(self.sync_bits);
        if budget_bits <= 0.0 {
            return 0;
        }
        if self.per_axis_bits == 0 {
            return u32::MAX;
        }
        (budget_bits / f64::from(self.per_axis_bits)).floor() as u32
    }

    /// Refuses the load if it exceeds `budget_fraction` (in (0, 1]).
    pub fn check(&self, budget_fraction: f64) -> Result<(), BusLoadError> {
        if !(budget_fraction > 0.0 && budget_fraction <= 1.0) {
            return Err(BusLoadError::InvalidRate);
        }
        let load_fraction = self.load_fraction();
        if load_fraction > budget_fraction {
            return Err(BusLoadError::OverBudget {
                load_fraction,
                budget_fraction,
                max_axes: self.max_axes(budget_fraction),
            });
        }
        Ok(())
    }
}

impl fmt::Display for BusLoad {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let input = &self.input;
        writeln!(
            f,
            "bus {} bit/s, loop {} Hz: {:.0} bits per cycle",
            input.bitrate_bps, input.loop_rate_hz, self.capacity_bits_per_cycle
        )?;
        writeln!(
            f,
            "  SYNC ({} B): 47 + {} + stuffing {} = {} bits",
            input.sync_payload_bytes,
            8 * u32::from(input.sync_payload_bytes),
            self.sync_bits - frame_bits_nominal(input.sync_payload_bytes),
            self.sync_bits
        )?;
        for frame in input.frames() {
            let bits = frame_bits_worst_case(frame.payload_bytes);
            writeln!(
                f,
                "  {} ({} B): 47 + {} + stuffing {} = {} bits",
                frame.name,
                frame.payload_bytes,
                8 * u32::from(frame.payload_bytes),
                bits - frame_bits_nominal(frame.payload_bytes),
                bits
            )?;
        }
        writeln!(
            f,
            "  per cycle: {} + {} axes x {} = {} bits worst case ({} nominal)",
            self.sync_bits,
            input.n_axes,
            self.per_axis_bits,
            self.total_bits_per_cycle,
            self.nominal_bits_per_cycle
        )?;
        write!(
            f,
            "  load: {} / {:.0} = {:.1} % worst case ({:.1} % nominal)",
            self.total_bits_per_cycle,
            self.capacity_bits_per_cycle,
            self.load_fraction() * 100.0,
            self.nominal_load_fraction() * 100.0
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bits_match_the_reference_table() {
        let table = [
            (0, 47, 55),
            (1, 55, 65),
            (2, 63, 75),
            (4, 79, 95),
            (6, 95, 115),
            (8, 111, 135),
        ];
        for (payload, nominal, worst) in table {
            assert_eq!(frame_bits_nominal(payload), nominal, "{payload} B nominal");
            assert_eq!(
                frame_bits_worst_case(payload),
                worst,
                "{payload} B worst case"
            );
        }
    }

    #[test]
    fn worked_example_four_plus_eight_bytes() {
        // §4: SYNC 55 + per axis 95 + 135 = 230; 4 axes fit at 100 %, 3 at 75 %.
        let load = BusLoadInput::cst(4, 1_000_000, 1000, false)
            .compute()
            .unwrap();
        assert_eq!(load.sync_bits(), 55);
        assert_eq!(load.per_axis_bits(), 230);
        assert_eq!(load.total_bits_per_cycle(), 975);
        assert_eq!(load.capacity_bits_per_cycle(), 1000.0);
        assert!((load.load_fraction() - 0.975).abs() < 1e-12);
        assert_eq!(load.max_axes(1.0), 4);
        assert_eq!(load.max_axes(0.75), 3);
        assert!(matches!(
            load.check(DEFAULT_LOAD_BUDGET),
            Err(BusLoadError::OverBudget { max_axes: 3, .. })
        ));
        let three = BusLoadInput::cst(3, 1_000_000, 1000, false)
            .check(DEFAULT_LOAD_BUDGET)
            .unwrap();
        assert_eq!(three.total_bits_per_cycle(), 745);
    }

    #[test]
    fn axes_per_bus_table() {
        // §4 table: (rpdo bytes, tpdo bytes) → (nominal @100 %, worst @100 %, worst @75 %).
        let rows = [
            ((2, 8), (5, 4, 3)),
            ((4, 8), (5, 4, 3)),
            ((4, 6), (5, 4, 3)),
            ((8, 8), (4, 3, 2)),
        ];
        for ((rpdo, tpdo), (nominal_100, worst_100, worst_75)) in rows {
            let load = BusLoadInput::new(1, 1_000_000, 1000)
                .with_frame("RPDO1", rpdo)
                .unwrap()
                .with_frame("TPDO1", tpdo)
                .unwrap()
                .compute()
                .unwrap();
            assert_eq!(load.max_axes(1.0), worst_100, "{rpdo}+{tpdo} worst 100 %");
            assert_eq!(load.max_axes(0.75), worst_75, "{rpdo}+{tpdo} worst 75 %");
            let nominal_axes = (1000 - 47) / (frame_bits_nominal(rpdo) + frame_bits_nominal(tpdo));
            assert_eq!(nominal_axes, nominal_100, "{rpdo}+{tpdo} nominal");
        }
    }

    #[test]
    fn tpdo2_reduces_capacity() {
        // A 6-byte TPDO2 on top of 4 + 8 fits 2 axes at 75 %; an 8-byte one 2 at 100 %, 1 at 75 %.
        let six = BusLoadInput::cst(1, 1_000_000, 1000, false)
            .with_frame("TPDO2", 6)
            .unwrap()
            .compute()
            .unwrap();
        assert_eq!(six.per_axis_bits(), 345);
        assert_eq!(six.max_axes(0.75), 2);
        let eight = BusLoadInput::cst(1, 1_000_000, 1000, false)
            .with_frame("TPDO2", 8)
            .unwrap()
            .compute()
            .unwrap();
        assert_eq!(eight.max_axes(1.0), 2);
        assert_eq!(eight.max_axes(0.75), 1);
        // tdcim's own 4-byte velocity TPDO2.
        let cst_velocity = BusLoadInput::cst(2, 1_000_000, 1000, true)
            .check(DEFAULT_LOAD_BUDGET)
            .unwrap();
        assert_eq!(cst_velocity.per_axis_bits(), 325);
        assert_eq!(cst_velocity.total_bits_per_cycle(), 705);
    }

    #[test]
    fn display_shows_the_arithmetic() {
        let load = BusLoadInput::cst(3, 1_000_000, 1000, false)
            .compute()
            .unwrap();
        assert_eq!(
            load.to_string(),
            "bus 1000000 bit/s, loop 1000 Hz: 1000 bits per cycle\n\
             \x20 SYNC (0 B): 47 + 0 + stuffing 8 = 55 bits\n\
             \x20 RPDO1 (4 B): 47 + 32 + stuffing 16 = 95 bits\n\
             \x20 TPDO1 (8 B): 47 + 64 + stuffing 24 = 135 bits\n\
             \x20 per cycle: 55 + 3 axes x 230 = 745 bits worst case (617 nominal)\n\
             \x20 load: 745 / 1000 = 74.5 % worst case (61.7 % nominal)"
        );
        let error = BusLoadInput::cst(4, 1_000_000, 1000, false)
            .check(0.75)
            .unwrap_err();
        assert_eq!(
            error.to_string(),
            "worst-case bus load 97.5 % exceeds the budget of 75.0 % (at most 3 axes fit)"
        );
    }

    #[test]
    fn invalid_inputs_are_refused() {
        assert_eq!(
            BusLoadInput::cst(1, 0, 1000, false).compute(),
            Err(BusLoadError::InvalidRate)
        );
        assert_eq!(
            BusLoadInput::cst(1, 1_000_000, 0, false).compute(),
            Err(BusLoadError::InvalidRate)
        );
        assert_eq!(
            BusLoadInput::cst(1, 1_000_000, 1000, false).check(0.0),
            Err(BusLoadError::InvalidRate)
        );
        assert_eq!(
            BusLoadInput::new(1, 1, 1).with_frame("X", 9),
            Err(BusLoadError::PayloadTooLong(9))
        );
        let mut input = BusLoadInput::new(1, 1_000_000, 1000);
        for _ in 0..MAX_FRAMES_PER_AXIS {
            input = input.with_frame("X", 1).unwrap();
        }
        assert_eq!(input.with_frame("X", 1), Err(BusLoadError::TooManyFrames));
    }
}
