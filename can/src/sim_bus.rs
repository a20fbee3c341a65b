//! An in-process CAN bus for tests: one [`Master`] and N [`DriveEmulator`]s exchanging
//! frames in a deterministic order, with per-id fault injection (drop, delay by k cycles,
//! corrupt) and a frame log. Test infrastructure: it allocates, unlike the master's
//! cyclic path.

use std::collections::VecDeque;

use crate::emulator::DriveEmulator;
use crate::frame::{CanFrame, FrameBuffer};
use crate::master::{Master, MasterStatus};

/// What happens to frames with a given id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultRule {
    /// The frame is lost.
    Drop,
    /// The frame is held and put on the bus at the start of the cycle `cycles` later,
    /// before that cycle's SYNC (so it misses the receive window it was meant for).
    Delay {
        /// Cycles of delay (≥ 1).
        cycles: u64,
    },
    /// Payload bytes are XORed with `xor_mask`, and the length replaced if `len` is set.
    Corrupt {
        /// XOR mask over the 8 data bytes.
        xor_mask: [u8; 8],
        /// New payload length.
        len: Option<u8>,
    },
}

/// Who put a frame on the bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sender {
    /// The master.
    Master,
    /// Drive number `idx` (index into [`InProcessBus::drives`]).
    Drive(usize),
    /// A test injecting frames.
    External,
}

/// Counters of the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames delivered.
    pub n_delivered: u64,
    /// Frames dropped by a rule or a muted drive.
    pub n_dropped: u64,
    /// Frames delayed.
    pub n_delayed: u64,
    /// Frames corrupted.
    pub n_corrupted: u64,
}

/// One master and N drives on a lossless, in-order bus unless rules say otherwise.
pub struct InProcessBus {
    /// The master.
    pub master: Master,
    /// The drives.
    pub drives: Vec<DriveEmulator>,
    rules: Vec<(u16, FaultRule)>,
    muted: Vec<bool>,
    delayed: Vec<(u64, Sender, CanFrame)>,
    log: Vec<(u64, Sender, CanFrame)>,
    stats: BusStats,
    cycle_period_ns: u64,
    cycle_idx: u64,
    now_ns: u64,
}

impl InProcessBus {
    /// Connects a master and drives; time starts at 0 with the drives powered off.
    pub fn new(master: Master, drives: Vec<DriveEmulator>, cycle_period_ns: u64) -> Self {
        let n_drives = drives.len();
        Self {
            master,
            drives,
            rules: Vec::new(),
            muted: vec![false; n_drives],
            delayed: Vec::new(),
            log: Vec::new(),
            stats: BusStats::default(),
            cycle_period_ns,
            cycle_idx: 0,
            now_ns: 0,
        }
    }

    /// Current time.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }
    /// Cycles run.
    pub fn cycle_idx(&self) -> u64 {
        self.cycle_idx
    }
    /// Counters.
    pub fn stats(&self) -> BusStats {
        self.stats
    }
    /// Every frame put on the bus: (cycle, sender, frame).
    pub fn log(&self) -> &[(u64, Sender, CanFrame)] {
        &self.log
    }
    /// Clears the log.
    pub fn clear_log(&mut self) {
        self.log.clear();
    }

    /// Applies `rule` to every frame with `id` (replacing an earlier rule for it).
    pub fn set_rule(&mut self, id: u16, rule: FaultRule) {
        self.rules.retain(|(rule_id, _)| *rule_id != id);
        self.rules.push((id, rule));
    }
    /// Removes the rule for `id`.
    pub fn clear_rule(&mut self, id: u16) {
        self.rules.retain(|(rule_id, _)| *rule_id != id);
    }
    /// A muted drive neither receives nor sends (it "stops answering").
    pub fn set_muted(&mut self, drive_idx: usize, muted: bool) {
        if let Some(slot) = self.muted.get_mut(drive_idx) {
            *slot = muted;
        }
    }

    /// Powers on every drive (boot-up messages go on the bus).
    pub fn power_on_drives(&mut self) {
        for drive_idx in 0..self.drives.len() {
            let mut out = FrameBuffer::<8>::new();
            let _ = self.drives[drive_idx].power_on(self.now_ns, &mut out);
            self.transmit_all(out.as_slice(), Sender::Drive(drive_idx));
        }
    }

    /// Puts a frame on the bus as a third party.
    pub fn inject(&mut self, frame: CanFrame) {
        self.transmit_all(&[frame], Sender::External);
    }

    /// Injects a drive fault (EMCY goes on the bus).
    pub fn inject_drive_fault(&mut self, drive_idx: usize, error_code: u16) {
        let mut out = FrameBuffer::<8>::new();
        if let Some(drive) = self.drives.get_mut(drive_idx) {
            let _ = drive.inject_fault(error_code, &mut out);
        }
        self.transmit_all(out.as_slice(), Sender::Drive(drive_idx));
    }

    /// One cycle: advance time, release delayed frames, tick drives, master
    /// `begin_cycle` (SYNC / SDO), `collect_feedback`, `send_commands(torques_nm)`.
    pub fn run_cycle(&mut self, torques_nm: &[f64]) -> MasterStatus {
        if self.cycle_idx > 0 {
            self.now_ns += self.cycle_period_ns;
        }
        self.cycle_idx += 1;
        let now_ns = self.now_ns;
        let due: Vec<(u64, Sender, CanFrame)> = self
            .delayed
            .iter()
            .copied()
            .filter(|(release_cycle, _, _)| *release_cycle <= self.cycle_idx)
            .collect();
        self.delayed
            .retain(|(release_cycle, _, _)| *release_cycle > self.cycle_idx);
        for (_, sender, frame) in due {
            self.deliver(frame, sender);
        }
        for drive_idx in 0..self.drives.len() {
            let mut out = FrameBuffer::<8>::new();
            let _ = self.drives[drive_idx].tick(now_ns, &mut out);
            self.transmit_all(out.as_slice(), Sender::Drive(drive_idx));
        }
        let mut out = FrameBuffer::<64>::new();
        let _ = self.master.begin_cycle(now_ns, &mut out);
        self.transmit_all(out.as_slice(), Sender::Master);
        self.master.collect_feedback(now_ns);
        out.clear();
        let _ = self.master.send_commands(now_ns, torques_nm, &mut out);
        self.transmit_all(out.as_slice(), Sender::Master);
        self.master.status()
    }

    /// Runs cycles until `done` returns true or `max_cycles` ran; returns the cycles run.
    pub fn run_until(
        &mut self,
        max_cycles: u64,
        torques_nm: &[f64],
        mut done: impl FnMut(&MasterStatus) -> bool,
    ) -> Option<u64> {
        for n_cycles in 1..=max_cycles {
            let status = self.run_cycle(torques_nm);
            if done(&status) {
                return Some(n_cycles);
            }
        }
        None
    }

    /// Master shutdown frames go on the bus.
    pub fn shutdown(&mut self) -> MasterStatus {
        let mut out = FrameBuffer::<64>::new();
        let status = self.master.shutdown(self.now_ns, &mut out);
        self.transmit_all(out.as_slice(), Sender::Master);
        status.unwrap_or_else(|_| self.master.status())
    }

    fn transmit_all(&mut self, frames: &[CanFrame], sender: Sender) {
        for frame in frames {
            self.transmit(*frame, sender);
        }
    }

    fn transmit(&mut self, frame: CanFrame, sender: Sender) {
        if let Sender::Drive(drive_idx) = sender
            && self.muted.get(drive_idx).copied().unwrap_or(false)
        {
            self.stats.n_dropped += 1;
            return;
        }
        let rule = self
            .rules
            .iter()
            .find(|(id, _)| *id == frame.id())
            .map(|(_, rule)| *rule);
        match rule {
            None => self.deliver(frame, sender),
            Some(FaultRule::Drop) => self.stats.n_dropped += 1,
            Some(FaultRule::Delay { cycles }) => {
                self.stats.n_delayed += 1;
                self.delayed
                    .push((self.cycle_idx + cycles.max(1), sender, frame));
            }
            Some(FaultRule::Corrupt { xor_mask, len }) => {
                self.stats.n_corrupted += 1;
                let mut data = frame.raw_data();
                for (byte, mask) in data.iter_mut().zip(xor_mask) {
                    *byte ^= mask;
                }
                let len = len.unwrap_or(frame.len()).min(8);
                let corrupted = CanFrame::from_parts(frame.id(), len, data).unwrap_or(frame);
                self.deliver(corrupted, sender);
            }
        }
    }

    /// Delivers to every node except the sender, then transmits what the drives answer.
    fn deliver(&mut self, frame: CanFrame, sender: Sender) {
        self.log.push((self.cycle_idx, sender, frame));
        self.stats.n_delivered += 1;
        let mut responses: VecDeque<(CanFrame, Sender)> = VecDeque::new();
        if sender != Sender::Master {
            self.master.handle_frame(&frame, self.now_ns);
        }
        for drive_idx in 0..self.drives.len() {
            if sender == Sender::Drive(drive_idx) || self.muted[drive_idx] {
                continue;
            }
            let mut out = FrameBuffer::<16>::new();
            let _ = self.drives[drive_idx].handle_frame(&frame, self.now_ns, &mut out);
            responses.extend(
                out.as_slice()
                    .iter()
                    .map(|f| (*f, Sender::Drive(drive_idx))),
            );
        }
        while let Some((response, response_sender)) = responses.pop_front() {
            self.transmit(response, response_sender);
        }
    }
}
