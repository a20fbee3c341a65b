//! PDOs: mapping entries, the SDO write sequence that configures a PDO's communication
//! and mapping parameters, and the fixed CST layout tdcim uses (RPDO1, TPDO1, TPDO2),
//! encoded little-endian.

use crate::frame::{
    COB_RPDO1_BASE, COB_TPDO1_BASE, CanFrame, Cob, FrameError, NodeId, le_u16, le_u32,
};
use crate::od;
use crate::sdo::{ObjectAddress, SdoValue};

/// Largest number of entries a PDO mapping holds.
pub const MAX_MAPPED_ENTRIES: usize = 8;
/// COB-ID bit 31: PDO does not exist / is disabled.
pub const PDO_COB_ID_INVALID: u32 = 1 << 31;
/// COB-ID bit 30 of a TPDO: no RTR allowed. tdcim never requests PDOs by remote frame
/// (CiA recommends against RTR), so every TPDO it configures has this bit set.
pub const PDO_COB_ID_NO_RTR: u32 = 1 << 30;
/// Transmission type 1: synchronous, on every SYNC.
pub const TRANSMISSION_SYNC_EVERY: u8 = 1;

/// One mapping entry: `index << 16 | sub << 8 | bit_length`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PdoMapEntry {
    /// Mapped object index.
    pub index: u16,
    /// Mapped sub-index.
    pub sub: u8,
    /// Length of the mapped object in bits.
    pub bit_length: u8,
}

impl PdoMapEntry {
    /// Builds an entry.
    pub const fn new(index: u16, sub: u8, bit_length: u8) -> Self {
        Self {
            index,
            sub,
            bit_length,
        }
    }

    /// The U32 written to the mapping object.
    pub const fn word(self) -> u32 {
        ((self.index as u32) << 16) | ((self.sub as u32) << 8) | self.bit_length as u32
    }

    /// Parses a mapping word.
    pub const fn from_word(word: u32) -> Self {
        Self {
            index: (word >> 16) as u16,
            sub: (word >> 8) as u8,
            bit_length: word as u8,
        }
    }
}

/// Controlword mapped as 16 bits.
pub const MAP_CONTROLWORD: PdoMapEntry = PdoMapEntry::new(od::CONTROLWORD, 0, 16);
/// Target torque mapped as 16 bits.
pub const MAP_TARGET_TORQUE: PdoMapEntry = PdoMapEntry::new(od::TARGET_TORQUE, 0, 16);
/// Statusword mapped as 16 bits.
pub const MAP_STATUSWORD: PdoMapEntry = PdoMapEntry::new(od::STATUSWORD, 0, 16);
/// Position actual mapped as 32 bits.
pub const MAP_POSITION_ACTUAL: PdoMapEntry = PdoMapEntry::new(od::POSITION_ACTUAL, 0, 32);
/// Torque actual mapped as 16 bits.
pub const MAP_TORQUE_ACTUAL: PdoMapEntry = PdoMapEntry::new(od::TORQUE_ACTUAL, 0, 16);
/// Velocity actual mapped as 32 bits.
pub const MAP_VELOCITY_ACTUAL: PdoMapEntry = PdoMapEntry::new(od::VELOCITY_ACTUAL, 0, 32);

/// Receive (master → drive) or transmit (drive → master) PDO.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PdoDirection {
    /// RPDO: consumed by the drive.
    Receive,
    /// TPDO: produced by the drive.
    Transmit,
}

/// One SDO write of a configuration sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoWrite {
    /// Object written.
    pub address: ObjectAddress,
    /// Value written.
    pub value: SdoValue,
}

/// Communication and mapping parameters of one PDO.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PdoConfig {
    direction: PdoDirection,
    pdo_number: u8,
    cob_id: u16,
    transmission_type: u8,
    entries: [PdoMapEntry; MAX_MAPPED_ENTRIES],
    n_entries: u8,
}

/// Invalid PDO configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PdoConfigError {
    /// PDO number outside 1..=4.
    PdoNumber(u8),
    /// More than 8 entries, or more than 64 bits in total.
    TooLong,
    /// An entry length that is not a whole number of bytes.
    NotByteAligned(PdoMapEntry),
}

impl core::fmt::Display for PdoConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PdoConfigError::PdoNumber(n) => write!(f, "PDO number {n} is outside 1..=4"),
            PdoConfigError::TooLong => f.write_str("PDO mapping exceeds 8 entries or 64 bits"),
            PdoConfigError::NotByteAligned(entry) => write!(
                f,
                "mapping entry 0x{:08X} is not a whole number of bytes",
                entry.word()
            ),
        }
    }
}

impl std::error::Error for PdoConfigError {}

impl PdoConfig {
    /// A PDO of the predefined connection set (`0x180/0x200 + 0x100·(n−1) + node`),
    /// synchronous on every SYNC, with the given mapping.
    pub fn new(
        direction: PdoDirection,
        pdo_number: u8,
        node: NodeId,
        mapping: &[PdoMapEntry],
    ) -> Result<Self, PdoConfigError> {
        if !(1..=4).contains(&pdo_number) {
            return Err(PdoConfigError::PdoNumber(pdo_number));
        }
        if mapping.len() > MAX_MAPPED_ENTRIES {
            return Err(PdoConfigError::TooLong);
        }
        let mut n_bits = 0u32;
        for entry in mapping {
            if entry.bit_length == 0 || entry.bit_length % 8 != 0 {
                return Err(PdoConfigError::NotByteAligned(*entry));
            }
            n_bits += u32::from(entry.bit_length);
        }
        if n_bits > 64 {
            return Err(PdoConfigError::TooLong);
        }
        let mut entries = [PdoMapEntry::new(0, 0, 0); MAX_MAPPED_ENTRIES];
        entries[..mapping.len()].copy_from_slice(mapping);
        Ok(Self {
            direction,
            pdo_number,
            cob_id: default_pdo_cob_id(direction, pdo_number, node),
            transmission_type: TRANSMISSION_SYNC_EVERY,
            entries,
            n_entries: mapping.len() as u8,
        })
    }

    /// The PDO's direction.
    pub fn direction(&self) -> PdoDirection {
        self.direction
    }
    /// The PDO number, 1..=4.
    pub fn pdo_number(&self) -> u8 {
        self.pdo_number
    }
    /// The COB-ID the PDO uses.
    pub fn cob_id(&self) -> u16 {
        self.cob_id
    }
    /// The mapped entries.
    pub fn entries(&self) -> &[PdoMapEntry] {
        &self.entries[..usize::from(self.n_entries)]
    }
    /// Payload length in bytes.
    pub fn payload_bytes(&self) -> u8 {
        self.entries().iter().map(|e| e.bit_length / 8).sum()
    }

    /// Communication parameter index (`0x1400`/`0x1800 + n − 1`).
    pub fn comm_index(&self) -> u16 {
        comm_index(self.direction, self.pdo_number)
    }
    /// Mapping parameter index (`0x1600`/`0x1A00 + n − 1`).
    pub fn map_index(&self) -> u16 {
        let base = match self.direction {
            PdoDirection::Receive => od::RPDO_MAP_BASE,
            PdoDirection::Transmit => od::TPDO_MAP_BASE,
        };
        base + u16::from(self.pdo_number - 1)
    }

    /// Number of SDO writes in [`PdoConfig::write`]: 5 plus one per entry.
    pub fn n_writes(&self) -> usize {
        5 + usize::from(self.n_entries)
    }

    /// The `step_idx`-th write of the CiA 301 reconfiguration sequence: (1) COB-ID with
    /// bit 31 set (disable); (2) mapping count 0; (3) each entry; (4) mapping count;
    /// (5) transmission type; (6) COB-ID without bit 31 (enable).
    pub fn write(&self, step_idx: usize) -> Option<SdoWrite> {
        let n_entries = usize::from(self.n_entries);
        let cob_id = u32::from(self.cob_id) | no_rtr_bit(self.direction);
        let comm = self.comm_index();
        let map = self.map_index();
        let write = |index, sub, value| SdoWrite {
            address: ObjectAddress::new(index, sub),
            value,
        };
        Some(match step_idx {
            0 => write(comm, 1, SdoValue::u32(cob_id | PDO_COB_ID_INVALID)),
            1 => write(map, 0, SdoValue::u8(0)),
            i if i < 2 + n_entries => {
                let entry = self.entries[i - 2];
                write(map, (i - 1) as u8, SdoValue::u32(entry.word()))
            }
            i if i == 2 + n_entries => write(map, 0, SdoValue::u8(self.n_entries)),
            i if i == 3 + n_entries => write(comm, 2, SdoValue::u8(self.transmission_type)),
            i if i == 4 + n_entries => write(comm, 1, SdoValue::u32(cob_id)),
            _ => return None,
        })
    }
}

/// Communication parameter index of a PDO.
pub fn comm_index(direction: PdoDirection, pdo_number: u8) -> u16 {
    let base = match direction {
        PdoDirection::Receive => od::RPDO_COMM_BASE,
        PdoDirection::Transmit => od::TPDO_COMM_BASE,
    };
    base + u16::from(pdo_number.saturating_sub(1))
}

/// The predefined-connection-set COB-ID of a PDO.
pub fn default_pdo_cob_id(direction: PdoDirection, pdo_number: u8, node: NodeId) -> u16 {
    let base = match direction {
        PdoDirection::Receive => COB_RPDO1_BASE,
        PdoDirection::Transmit => COB_TPDO1_BASE,
    };
    base + 0x100 * u16::from(pdo_number.saturating_sub(1)) + u16::from(node.get())
}

/// Bit 30 (no RTR) for a TPDO's COB-ID, 0 for an RPDO's (where the bit is reserved).
pub fn no_rtr_bit(direction: PdoDirection) -> u32 {
    match direction {
        PdoDirection::Receive => 0,
        PdoDirection::Transmit => PDO_COB_ID_NO_RTR,
    }
}

/// The SDO write that disables a PDO (COB-ID with bit 31 set; bit 30 too for a TPDO).
pub fn disable_pdo_write(direction: PdoDirection, pdo_number: u8, node: NodeId) -> SdoWrite {
    SdoWrite {
        address: ObjectAddress::new(comm_index(direction, pdo_number), 1),
        value: SdoValue::u32(
            u32::from(default_pdo_cob_id(direction, pdo_number, node))
                | PDO_COB_ID_INVALID
                | no_rtr_bit(direction),
        ),
    }
}

/// The CST RPDO1 mapping: controlword, target torque (4 bytes).
pub fn cst_rpdo1_config(node: NodeId) -> PdoConfig {
    build_fixed(
        PdoDirection::Receive,
        1,
        node,
        &[MAP_CONTROLWORD, MAP_TARGET_TORQUE],
    )
}

/// The CST TPDO1 mapping: statusword, position actual, torque actual (8 bytes).
pub fn cst_tpdo1_config(node: NodeId) -> PdoConfig {
    build_fixed(
        PdoDirection::Transmit,
        1,
        node,
        &[MAP_STATUSWORD, MAP_POSITION_ACTUAL, MAP_TORQUE_ACTUAL],
    )
}

/// The optional CST TPDO2 mapping: velocity actual (4 bytes).
pub fn cst_tpdo2_config(node: NodeId) -> PdoConfig {
    build_fixed(PdoDirection::Transmit, 2, node, &[MAP_VELOCITY_ACTUAL])
}

fn build_fixed(
    direction: PdoDirection,
    pdo_number: u8,
    node: NodeId,
    mapping: &[PdoMapEntry],
) -> PdoConfig {
    // The fixed layouts are valid by construction (checked by tests); fall back to an
    // empty mapping rather than panicking.
    PdoConfig::new(direction, pdo_number, node, mapping).unwrap_or(PdoConfig {
        direction,
        pdo_number,
        cob_id: default_pdo_cob_id(direction, pdo_number, node),
        transmission_type: TRANSMISSION_SYNC_EVERY,
        entries: [PdoMapEntry::new(0, 0, 0); MAX_MAPPED_ENTRIES],
        n_entries: 0,
    })
}

/// CST RPDO1 (`0x200 + id`, 4 bytes): controlword, target torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CstRpdo1 {
    /// `0x6040`.
    pub controlword: u16,
    /// `0x6071`, ‰ of rated torque.
    pub target_torque_permille: i16,
}

/// Payload length of [`CstRpdo1`].
pub const CST_RPDO1_BYTES: u8 = 4;
/// Payload length of [`CstTpdo1`].
pub const CST_TPDO1_BYTES: u8 = 8;
/// Payload length of [`CstTpdo2`].
pub const CST_TPDO2_BYTES: u8 = 4;

fn check_pdo(
    frame: &CanFrame,
    want_tpdo: bool,
    pdo_number: u8,
    len: u8,
) -> Result<NodeId, FrameError> {
    let id = frame.id();
    let node = match frame.cob() {
        Cob::Tpdo {
            pdo_number: n,
            node,
        } if want_tpdo && n == pdo_number => node,
        Cob::Rpdo {
            pdo_number: n,
            node,
        } if !want_tpdo && n == pdo_number => node,
        _ => return Err(FrameError::UnexpectedId { id }),
    };
    if frame.len() != len {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    Ok(node)
}

impl CstRpdo1 {
    /// Encodes to `0x200 + node`.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let cw = self.controlword.to_le_bytes();
        let torque = self.target_torque_permille.to_le_bytes();
        CanFrame::new_unchecked(
            default_pdo_cob_id(PdoDirection::Receive, 1, node),
            &[cw[0], cw[1], torque[0], torque[1]],
        )
    }

    /// Decodes an RPDO1 frame.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Self), FrameError> {
        let node = check_pdo(frame, false, 1, CST_RPDO1_BYTES)?;
        let p = frame.payload();
        Ok((
            node,
            Self {
                controlword: le_u16(p, 0),
                target_torque_permille: le_u16(p, 2) as i16,
            },
        ))
    }
}

/// CST TPDO1 (`0x180 + id`, 8 bytes): statusword, position actual, torque actual.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CstTpdo1 {
    /// `0x6041`.
    pub statusword: u16,
    /// `0x6064`, encoder increments.
    pub position_counts: i32,
    /// `0x6077`, ‰ of rated torque.
    pub torque_actual_permille: i16,
}

impl CstTpdo1 {
    /// Encodes to `0x180 + node`.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let sw = self.statusword.to_le_bytes();
        let pos = self.position_counts.to_le_bytes();
        let torque = self.torque_actual_permille.to_le_bytes();
        CanFrame::new_unchecked(
            default_pdo_cob_id(PdoDirection::Transmit, 1, node),
            &[
                sw[0], sw[1], pos[0], pos[1], pos[2], pos[3], torque[0], torque[1],
            ],
        )
    }

    /// Decodes a TPDO1 frame.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Self), FrameError> {
        let node = check_pdo(frame, true, 1, CST_TPDO1_BYTES)?;
        let p = frame.payload();
        Ok((
            node,
            Self {
                statusword: le_u16(p, 0),
                position_counts: le_u32(p, 2) as i32,
                torque_actual_permille: le_u16(p, 6) as i16,
            },
        ))
    }
}

/// CST TPDO2 (`0x280 + id`, 4 bytes): velocity actual.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CstTpdo2 {
    /// `0x606C`, increments per second.
    pub velocity_counts_per_s: i32,
}

impl CstTpdo2 {
    /// Encodes to `0x280 + node`.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        CanFrame::new_unchecked(
            default_pdo_cob_id(PdoDirection::Transmit, 2, node),
            &self.velocity_counts_per_s.to_le_bytes(),
        )
    }

    /// Decodes a TPDO2 frame.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Self), FrameError> {
        let node = check_pdo(frame, true, 2, CST_TPDO2_BYTES)?;
        Ok((
            node,
            Self {
                velocity_counts_per_s: le_u32(frame.payload(), 0) as i32,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sdo::download_request;

    fn node(raw: u8) -> NodeId {
        NodeId::new(raw).unwrap()
    }

    fn frames(config: &PdoConfig, node_id: NodeId) -> Vec<String> {
        (0..config.n_writes())
            .map(|i| {
                let w = config.write(i).unwrap();
                download_request(node_id, w.address, w.value).to_string()
            })
            .collect()
    }

    #[test]
    fn rpdo1_configuration_matches_reference_steps_7_to_13() {
        let n5 = node(5);
        let config = cst_rpdo1_config(n5);
        assert_eq!(config.payload_bytes(), 4);
        assert_eq!(
            frames(&config, n5),
            [
                "605#2300140105020080",
                "605#2F00160000000000",
                "605#2300160110004060",
                "605#2300160210007160",
                "605#2F00160002000000",
                "605#2F00140201000000",
                "605#2300140105020000",
            ]
        );
        assert_eq!(config.write(7), None);
    }

    #[test]
    fn tpdo1_configuration_matches_reference_steps_14_to_21() {
        let n5 = node(5);
        let config = cst_tpdo1_config(n5);
        assert_eq!(config.payload_bytes(), 8);
        assert_eq!(
            frames(&config, n5),
            [
                // Bit 30 set: no RTR on this TPDO (0xC0000185 to disable, 0x40000185 to enable).
                "605#23001801850100C0",
                "605#2F001A0000000000",
                "605#23001A0110004160",
                "605#23001A0220006460",
                "605#23001A0310007760",
                "605#2F001A0003000000",
                "605#2F00180201000000",
                "605#2300180185010040",
            ]
        );
    }

    #[test]
    fn tpdo2_and_disable_writes() {
        let n3 = node(3);
        let config = cst_tpdo2_config(n3);
        assert_eq!(config.cob_id(), 0x283);
        assert_eq!(config.comm_index(), 0x1801);
        assert_eq!(config.map_index(), 0x1A01);
        assert_eq!(
            frames(&config, n3),
            [
                "603#23011801830200C0",
                "603#2F011A0000000000",
                "603#23011A0120006C60",
                "603#2F011A0001000000",
                "603#2F01180201000000",
                "603#2301180183020040",
            ]
        );
        let disable_tpdo = disable_pdo_write(PdoDirection::Transmit, 4, n3);
        assert_eq!(
            download_request(n3, disable_tpdo.address, disable_tpdo.value).to_string(),
            "603#23031801830400C0"
        );
        let disable = disable_pdo_write(PdoDirection::Receive, 3, n3);
        assert_eq!(
            download_request(n3, disable.address, disable.value).to_string(),
            "603#2302140103040080"
        );
    }

    #[test]
    fn invalid_mappings_are_rejected() {
        let n1 = node(1);
        assert_eq!(
            PdoConfig::new(PdoDirection::Transmit, 5, n1, &[]),
            Err(PdoConfigError::PdoNumber(5))
        );
        assert_eq!(
            PdoConfig::new(PdoDirection::Transmit, 1, n1, &[MAP_POSITION_ACTUAL; 3]),
            Err(PdoConfigError::TooLong)
        );
        let odd = PdoMapEntry::new(0x6040, 0, 12);
        assert_eq!(
            PdoConfig::new(PdoDirection::Receive, 1, n1, &[odd]),
            Err(PdoConfigError::NotByteAligned(odd))
        );
        assert_eq!(PdoMapEntry::from_word(0x6064_0020), MAP_POSITION_ACTUAL);
    }

    #[test]
    fn cst_rpdo1_golden_frame() {
        // §3.3 step 27: cw = 0x000F, target torque = 500 ‰.
        let rpdo = CstRpdo1 {
            controlword: 0x000F,
            target_torque_permille: 500,
        };
        let frame = rpdo.encode(node(5));
        assert_eq!(frame.to_string(), "205#0F00F401");
        assert_eq!(CstRpdo1::decode(&frame), Ok((node(5), rpdo)));
        let negative = CstRpdo1 {
            controlword: 0x0006,
            target_torque_permille: -2,
        };
        assert_eq!(negative.encode(node(1)).to_string(), "201#0600FEFF");
    }

    #[test]
    fn cst_tpdo_golden_frames() {
        let tpdo1 = CstTpdo1 {
            statusword: 0x0237,
            position_counts: -2,
            torque_actual_permille: 500,
        };
        let frame = tpdo1.encode(node(5));
        assert_eq!(frame.to_string(), "185#3702FEFFFFFFF401");
        assert_eq!(CstTpdo1::decode(&frame), Ok((node(5), tpdo1)));
        let tpdo2 = CstTpdo2 {
            velocity_counts_per_s: 0x0102_0304,
        };
        let frame2 = tpdo2.encode(node(5));
        assert_eq!(frame2.to_string(), "285#04030201");
        assert_eq!(CstTpdo2::decode(&frame2), Ok((node(5), tpdo2)));
    }

    #[test]
    fn cst_decoders_check_id_and_length() {
        let short = CanFrame::new(0x185, &[0x37, 0x02]).unwrap();
        assert_eq!(
            CstTpdo1::decode(&short),
            Err(FrameError::UnexpectedLength { id: 0x185, len: 2 })
        );
        let tpdo2_id = CanFrame::new(0x285, &[0; 8]).unwrap();
        assert_eq!(
            CstTpdo1::decode(&tpdo2_id),
            Err(FrameError::UnexpectedId { id: 0x285 })
        );
        let rpdo_as_tpdo = CanFrame::new(0x205, &[0; 4]).unwrap();
        assert_eq!(
            CstTpdo2::decode(&rpdo_as_tpdo),
            Err(FrameError::UnexpectedId { id: 0x205 })
        );
        assert_eq!(
            CstRpdo1::decode(&CanFrame::new(0x185, &[0; 4]).unwrap()),
            Err(FrameError::UnexpectedId { id: 0x185 })
        );
    }
}
