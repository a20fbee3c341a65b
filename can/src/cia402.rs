//! CiA 402 drive profile: controlword and statusword bits, the drive state machine
//! (statusword decode, drive-side transitions, master-side "next controlword"), and
//! modes of operation.

use core::fmt;

/// Controlword bit 0: switch on.
pub const CW_SWITCH_ON: u16 = 1 << 0;
/// Controlword bit 1: enable voltage.
pub const CW_ENABLE_VOLTAGE: u16 = 1 << 1;
/// Controlword bit 2: quick stop (active low: 0 requests a quick stop).
pub const CW_QUICK_STOP: u16 = 1 << 2;
/// Controlword bit 3: enable operation.
pub const CW_ENABLE_OPERATION: u16 = 1 << 3;
/// Controlword bit 7: fault reset (acts on the rising edge).
pub const CW_FAULT_RESET: u16 = 1 << 7;
/// Controlword bit 8: halt.
pub const CW_HALT: u16 = 1 << 8;

/// Statusword bit 0: ready to switch on.
pub const SW_READY_TO_SWITCH_ON: u16 = 1 << 0;
/// Statusword bit 1: switched on.
pub const SW_SWITCHED_ON: u16 = 1 << 1;
/// Statusword bit 2: operation enabled.
pub const SW_OPERATION_ENABLED: u16 = 1 << 2;
/// Statusword bit 3: fault.
pub const SW_FAULT: u16 = 1 << 3;
/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 1 << 4;
/// Statusword bit 5: quick stop (1 = not in quick stop).
pub const SW_QUICK_STOP: u16 = 1 << 5;
/// Statusword bit 6: switch on disabled.
pub const SW_SWITCH_ON_DISABLED: u16 = 1 << 6;
/// Statusword bit 7: warning.
pub const SW_WARNING: u16 = 1 << 7;
/// Statusword bit 9: remote (controlword is processed).
pub const SW_REMOTE: u16 = 1 << 9;
/// Statusword bit 12: in CSx modes, the drive follows the target value.
pub const SW_FOLLOWS_TARGET: u16 = 1 << 12;

/// Mask for states identified by bits 0, 1, 2, 3, 6.
const MASK_WITHOUT_QS: u16 = 0x004F;
/// Mask for states identified by bits 0, 1, 2, 3, 5, 6.
const MASK_WITH_QS: u16 = 0x006F;

/// The CiA 402 power drive state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DriveState {
    /// Not ready to switch on (initialising).
    NotReadyToSwitchOn,
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on (power stage on, no torque).
    SwitchedOn,
    /// Operation enabled (torque follows the target).
    OperationEnabled,
    /// Quick stop active.
    QuickStopActive,
    /// Fault reaction active.
    FaultReactionActive,
    /// Fault.
    Fault,
}

impl DriveState {
    /// Decodes a statusword per the CiA 402 masks; `None` for a bit pattern that
    /// matches no state.
    pub const fn from_statusword(statusword: u16) -> Option<Self> {
        match statusword & MASK_WITHOUT_QS {
            0x0000 => return Some(DriveState::NotReadyToSwitchOn),
            0x0040 => return Some(DriveState::SwitchOnDisabled),
            0x000F => return Some(DriveState::FaultReactionActive),
            0x0008 => return Some(DriveState::Fault),
            _ => {}
        }
        match statusword & MASK_WITH_QS {
            0x0021 => Some(DriveState::ReadyToSwitchOn),
            0x0023 => Some(DriveState::SwitchedOn),
            0x0027 => Some(DriveState::OperationEnabled),
            0x0007 => Some(DriveState::QuickStopActive),
            _ => None,
        }
    }

    /// A typical statusword a drive reports in this state (state bits, voltage
    /// enabled where the power stage is on, remote); used by the emulator.
    pub const fn statusword(self) -> u16 {
        let state_bits = match self {
            DriveState::NotReadyToSwitchOn => 0x0000,
            DriveState::SwitchOnDisabled => 0x0040 | SW_VOLTAGE_ENABLED,
            DriveState::ReadyToSwitchOn => 0x0021 | SW_VOLTAGE_ENABLED,
            DriveState::SwitchedOn => 0x0023 | SW_VOLTAGE_ENABLED,
            DriveState::OperationEnabled => 0x0027 | SW_VOLTAGE_ENABLED,
            DriveState::QuickStopActive => 0x0007 | SW_VOLTAGE_ENABLED,
            DriveState::FaultReactionActive => 0x000F | SW_VOLTAGE_ENABLED,
            DriveState::Fault => 0x0008 | SW_VOLTAGE_ENABLED,
        };
        state_bits | SW_REMOTE
    }

    /// True when the drive applies the commanded torque.
    pub const fn applies_torque(self) -> bool {
        matches!(self, DriveState::OperationEnabled)
    }

    /// Drive-side transition on a new controlword (CiA 402 transitions 2–12, 15, 16).
    ///
    /// `previous_controlword` is needed for the rising edge of fault reset. Automatic
    /// transitions (0, 1, 13, 14, and 12 per `0x605A`) are the emulator's business.
    /// Enable operation from Ready to switch on goes to Switched on only (transition 3);
    /// the next controlword with enable operation then performs transition 4.
    pub fn on_controlword(self, previous_controlword: u16, controlword: u16) -> DriveState {
        let fault_reset_edge =
            controlword & CW_FAULT_RESET != 0 && previous_controlword & CW_FAULT_RESET == 0;
        let command = ControlwordCommand::decode(controlword);
        use ControlwordCommand as C;
        use DriveState as S;
        match (self, command) {
            (S::Fault, _) if fault_reset_edge => S::SwitchOnDisabled,
            (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => self,
            // While bit 7 is high (fault reset), the other bits are ignored.
            (_, _) if controlword & CW_FAULT_RESET != 0 => self,
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchOnDisabled, _) => S::SwitchOnDisabled,
            (S::ReadyToSwitchOn, C::SwitchOn | C::EnableOperation) => S::SwitchedOn,
            (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::ReadyToSwitchOn, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
            (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::SwitchedOn, C::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
            (S::OperationEnabled, C::EnableOperation) => S::OperationEnabled,
            (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
            (S::QuickStopActive, _) => S::QuickStopActive,
        }
    }
}

impl fmt::Display for DriveState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DriveState::NotReadyToSwitchOn => "not ready to switch on",
            DriveState::SwitchOnDisabled => "switch on disabled",
            DriveState::ReadyToSwitchOn => "ready to switch on",
            DriveState::SwitchedOn => "switched on",
            DriveState::OperationEnabled => "operation enabled",
            DriveState::QuickStopActive => "quick stop active",
            DriveState::FaultReactionActive => "fault reaction active",
            DriveState::Fault => "fault",
        })
    }
}

/// Master-side device control commands and the controlwords they are sent as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DriveCommand {
    /// `0x0006`: transitions 2, 6, 8.
    Shutdown,
    /// `0x0007`: transition 3.
    SwitchOn,
    /// `0x000F`: transitions 4, 16.
    EnableOperation,
    /// `0x0000`: transitions 7, 9, 10, 12.
    DisableVoltage,
    /// `0x0002`: transitions 7, 10, 11.
    QuickStop,
    /// `0x0007`: transition 5.
    DisableOperation,
    /// `0x0080`, sent after a controlword with bit 7 clear: transition 15.
    FaultReset,
}

impl DriveCommand {
    /// The controlword value for this command.
    pub const fn controlword(self) -> u16 {
        match self {
            DriveCommand::Shutdown => 0x0006,
            DriveCommand::SwitchOn | DriveCommand::DisableOperation => 0x0007,
            DriveCommand::EnableOperation => 0x000F,
            DriveCommand::DisableVoltage => 0x0000,
            DriveCommand::QuickStop => 0x0002,
            DriveCommand::FaultReset => 0x0080,
        }
    }
}

/// What a drive reads from controlword bits 3, 2, 1, 0 (bit 7 is handled separately,
/// being edge triggered).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControlwordCommand {
    /// `x x 0 x`.
    DisableVoltage,
    /// `x 0 1 x`.
    QuickStop,
    /// `x 1 1 0`.
    Shutdown,
    /// `0 1 1 1` (also "disable operation" from Operation enabled).
    SwitchOn,
    /// `1 1 1 1`.
    EnableOperation,
}

impl ControlwordCommand {
    /// Decodes bits 0–3 with the CiA 402 priorities.
    pub const fn decode(controlword: u16) -> Self {
        if controlword & CW_ENABLE_VOLTAGE == 0 {
            ControlwordCommand::DisableVoltage
        } else if controlword & CW_QUICK_STOP == 0 {
            ControlwordCommand::QuickStop
        } else if controlword & CW_SWITCH_ON == 0 {
            ControlwordCommand::Shutdown
        } else if controlword & CW_ENABLE_OPERATION == 0 {
            ControlwordCommand::SwitchOn
        } else {
            ControlwordCommand::EnableOperation
        }
    }
}

/// The next controlword that moves a drive from `state` toward Operation enabled.
///
/// `state` is `None` when the statusword matched no state (or none was received yet):
/// the master then sends disable voltage, which is safe in every state.
/// `previous_controlword` produces the fault-reset rising edge: in Fault, a controlword
/// with bit 7 set is followed by one with bit 7 clear, and vice versa.
/// From Quick stop active the path goes through Switch on disabled (disable voltage)
/// rather than transition 16, whose availability depends on `0x605A`.
pub fn next_controlword_toward_enabled(
    state: Option<DriveState>,
    previous_controlword: u16,
) -> u16 {
    let command = match state {
        None
        | Some(DriveState::NotReadyToSwitchOn)
        | Some(DriveState::FaultReactionActive)
        | Some(DriveState::QuickStopActive) => DriveCommand::DisableVoltage,
        Some(DriveState::Fault) => {
            if previous_controlword & CW_FAULT_RESET != 0 {
                DriveCommand::DisableVoltage
            } else {
                DriveCommand::FaultReset
            }
        }
        Some(DriveState::SwitchOnDisabled) => DriveCommand::Shutdown,
        Some(DriveState::ReadyToSwitchOn) => DriveCommand::SwitchOn,
        Some(DriveState::SwitchedOn) | Some(DriveState::OperationEnabled) => {
            DriveCommand::EnableOperation
        }
    };
    command.controlword()
}

/// Modes of operation (`0x6060` / `0x6061`, I8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModeOfOperation {
    /// 1: profile position.
    ProfilePosition,
    /// 2: velocity.
    Velocity,
    /// 3: profile velocity.
    ProfileVelocity,
    /// 4: profile torque.
    ProfileTorque,
    /// 6: homing.
    Homing,
    /// 7: interpolated position.
    InterpolatedPosition,
    /// 8: cyclic synchronous position.
    CyclicSynchronousPosition,
    /// 9: cyclic synchronous velocity.
    CyclicSynchronousVelocity,
    /// 10: cyclic synchronous torque, the mode tdcim uses.
    CyclicSynchronousTorque,
}

impl ModeOfOperation {
    /// The I8 value on the wire.
    pub const fn value(self) -> i8 {
        match self {
            ModeOfOperation::ProfilePosition => 1,
            ModeOfOperation::Velocity => 2,
            ModeOfOperation::ProfileVelocity => 3,
            ModeOfOperation::ProfileTorque => 4,
            ModeOfOperation::Homing => 6,
            ModeOfOperation::InterpolatedPosition => 7,
            ModeOfOperation::CyclicSynchronousPosition => 8,
            ModeOfOperation::CyclicSynchronousVelocity => 9,
            ModeOfOperation::CyclicSynchronousTorque => 10,
        }
    }

    /// Parses the I8 value.
    pub const fn from_value(value: i8) -> Option<Self> {
        match value {
            1 => Some(ModeOfOperation::ProfilePosition),
            2 => Some(ModeOfOperation::Velocity),
            3 => Some(ModeOfOperation::ProfileVelocity),
            4 => Some(ModeOfOperation::ProfileTorque),
            6 => Some(ModeOfOperation::Homing),
            7 => Some(ModeOfOperation::InterpolatedPosition),
            8 => Some(ModeOfOperation::CyclicSynchronousPosition),
            9 => Some(ModeOfOperation::CyclicSynchronousVelocity),
            10 => Some(ModeOfOperation::CyclicSynchronousTorque),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use DriveState as S;

    #[test]
    fn statusword_decode_matches_reference_vectors() {
        assert_eq!(
            DriveState::from_statusword(0x0637),
            Some(S::OperationEnabled)
        );
        assert_eq!(
            DriveState::from_statusword(0x0250),
            Some(S::SwitchOnDisabled)
        );
        assert_eq!(DriveState::from_statusword(0x0218), Some(S::Fault));
        assert_eq!(
            DriveState::from_statusword(0x0237),
            Some(S::OperationEnabled)
        );
        assert_eq!(
            DriveState::from_statusword(0x0000),
            Some(S::NotReadyToSwitchOn)
        );
        assert_eq!(
            DriveState::from_statusword(0x0021),
            Some(S::ReadyToSwitchOn)
        );
        assert_eq!(DriveState::from_statusword(0x0023), Some(S::SwitchedOn));
        assert_eq!(
            DriveState::from_statusword(0x0007),
            Some(S::QuickStopActive)
        );
        assert_eq!(
            DriveState::from_statusword(0x000F),
            Some(S::FaultReactionActive)
        );
        assert_eq!(DriveState::from_statusword(0x0001), None);
        assert_eq!(DriveState::from_statusword(0x0041), None);
    }

    #[test]
    fn emulator_statuswords_decode_to_their_state() {
        for state in [
            S::NotReadyToSwitchOn,
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::OperationEnabled,
            S::QuickStopActive,
            S::FaultReactionActive,
            S::Fault,
        ] {
            assert_eq!(DriveState::from_statusword(state.statusword()), Some(state));
        }
        assert_eq!(S::OperationEnabled.statusword(), 0x0237);
        assert_eq!(S::SwitchOnDisabled.statusword(), 0x0250);
        assert_eq!(S::Fault.statusword(), 0x0218);
    }

    #[test]
    fn command_controlwords_match_the_reference_table() {
        assert_eq!(DriveCommand::Shutdown.controlword(), 0x0006);
        assert_eq!(DriveCommand::SwitchOn.controlword(), 0x0007);
        assert_eq!(DriveCommand::EnableOperation.controlword(), 0x000F);
        assert_eq!(DriveCommand::DisableVoltage.controlword(), 0x0000);
        assert_eq!(DriveCommand::QuickStop.controlword(), 0x0002);
        assert_eq!(DriveCommand::DisableOperation.controlword(), 0x0007);
        assert_eq!(DriveCommand::FaultReset.controlword(), 0x0080);
    }

    #[test]
    fn controlword_decode_priorities() {
        use ControlwordCommand as C;
        assert_eq!(C::decode(0x0000), C::DisableVoltage);
        assert_eq!(C::decode(0x000D), C::DisableVoltage);
        assert_eq!(C::decode(0x0002), C::QuickStop);
        assert_eq!(C::decode(0x000B), C::QuickStop);
        assert_eq!(C::decode(0x0006), C::Shutdown);
        assert_eq!(C::decode(0x000E), C::Shutdown);
        assert_eq!(C::decode(0x0007), C::SwitchOn);
        assert_eq!(C::decode(0x000F), C::EnableOperation);
    }

    #[test]
    fn drive_transitions_follow_the_cia402_table() {
        let cases = [
            // (from, controlword, to); the CiA 402 transition number is in the comment.
            (S::SwitchOnDisabled, 0x06, S::ReadyToSwitchOn), // 2
            (S::ReadyToSwitchOn, 0x07, S::SwitchedOn),       // 3
            (S::SwitchedOn, 0x0F, S::OperationEnabled),      // 4
            (S::OperationEnabled, 0x07, S::SwitchedOn),      // 5
            (S::SwitchedOn, 0x06, S::ReadyToSwitchOn),       // 6
            (S::ReadyToSwitchOn, 0x00, S::SwitchOnDisabled), // 7
            (S::ReadyToSwitchOn, 0x02, S::SwitchOnDisabled), // 7
            (S::OperationEnabled, 0x06, S::ReadyToSwitchOn), // 8
            (S::OperationEnabled, 0x00, S::SwitchOnDisabled), // 9
            (S::SwitchedOn, 0x00, S::SwitchOnDisabled),      // 10
            (S::SwitchedOn, 0x02, S::SwitchOnDisabled),      // 10
            (S::OperationEnabled, 0x02, S::QuickStopActive), // 11
            (S::QuickStopActive, 0x00, S::SwitchOnDisabled), // 12
            (S::QuickStopActive, 0x0F, S::OperationEnabled), // 16
            (S::QuickStopActive, 0x06, S::QuickStopActive),
            (S::SwitchOnDisabled, 0x0F, S::SwitchOnDisabled),
            (S::ReadyToSwitchOn, 0x0F, S::SwitchedOn),
            (S::Fault, 0x0F, S::Fault),
            (S::FaultReactionActive, 0x80, S::FaultReactionActive),
        ];
        for (from, controlword, to) in cases {
            assert_eq!(
                from.on_controlword(0, controlword),
                to,
                "{from:?} + 0x{controlword:04X}"
            );
        }
    }

    #[test]
    fn fault_reset_needs_a_rising_edge() {
        assert_eq!(S::Fault.on_controlword(0x0000, 0x0080), S::SwitchOnDisabled);
        assert_eq!(S::Fault.on_controlword(0x0080, 0x0080), S::Fault);
        // Bit 7 high freezes the other bits outside Fault.
        assert_eq!(
            S::SwitchOnDisabled.on_controlword(0x0080, 0x0086),
            S::SwitchOnDisabled
        );
    }

    #[test]
    fn next_controlword_walks_every_state_to_operation_enabled() {
        for start in [
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::OperationEnabled,
            S::QuickStopActive,
            S::Fault,
        ] {
            let mut state = start;
            let mut previous_controlword = 0u16;
            let mut n_steps = 0;
            while state != S::OperationEnabled || n_steps == 0 {
                let controlword =
                    next_controlword_toward_enabled(Some(state), previous_controlword);
                state = state.on_controlword(previous_controlword, controlword);
                previous_controlword = controlword;
                n_steps += 1;
                assert!(n_steps <= 6, "{start:?} did not reach OperationEnabled");
            }
            assert_eq!(state, S::OperationEnabled);
        }
        assert_eq!(next_controlword_toward_enabled(None, 0), 0x0000);
        assert_eq!(
            next_controlword_toward_enabled(Some(S::Fault), 0x0000),
            0x0080
        );
        assert_eq!(
            next_controlword_toward_enabled(Some(S::Fault), 0x0080),
            0x0000
        );
        assert_eq!(
            next_controlword_toward_enabled(Some(S::SwitchOnDisabled), 0),
            0x0006
        );
        assert_eq!(
            next_controlword_toward_enabled(Some(S::ReadyToSwitchOn), 0),
            0x0007
        );
        assert_eq!(
            next_controlword_toward_enabled(Some(S::SwitchedOn), 0),
            0x000F
        );
    }

    #[test]
    fn modes_of_operation_values() {
        assert_eq!(ModeOfOperation::CyclicSynchronousTorque.value(), 10);
        assert_eq!(
            ModeOfOperation::from_value(10),
            Some(ModeOfOperation::CyclicSynchronousTorque)
        );
        assert_eq!(ModeOfOperation::from_value(5), None);
        for value in -128..=127i8 {
            if let Some(mode) = ModeOfOperation::from_value(value) {
                assert_eq!(mode.value(), value);
            }
        }
    }
}
