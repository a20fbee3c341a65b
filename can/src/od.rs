//! Object dictionary indices used by tdcim (CiA 301 communication area, CiA 402 profile).

/// `0x1000` device type (U32; low 16 bits = device profile number, 402 for drives).
pub const DEVICE_TYPE: u16 = 0x1000;
/// `0x1001` error register (U8).
pub const ERROR_REGISTER: u16 = 0x1001;
/// `0x1008` manufacturer device name (VISIBLE_STRING, read by segmented upload).
pub const DEVICE_NAME: u16 = 0x1008;
/// `0x100A` manufacturer software version (VISIBLE_STRING).
pub const SOFTWARE_VERSION: u16 = 0x100A;
/// `0x1006` communication cycle period (U32, µs).
pub const COMM_CYCLE_PERIOD: u16 = 0x1006;
/// `0x1017` producer heartbeat time (U16, ms).
pub const PRODUCER_HEARTBEAT_TIME: u16 = 0x1017;
/// `0x1018` identity object (sub 1 vendor id, 2 product code, 3 revision, 4 serial; U32).
pub const IDENTITY: u16 = 0x1018;
/// `0x1400` RPDO1 communication parameter (RPDO n at `+ n − 1`).
pub const RPDO_COMM_BASE: u16 = 0x1400;
/// `0x1600` RPDO1 mapping parameter (RPDO n at `+ n − 1`).
pub const RPDO_MAP_BASE: u16 = 0x1600;
/// `0x1800` TPDO1 communication parameter (TPDO n at `+ n − 1`).
pub const TPDO_COMM_BASE: u16 = 0x1800;
/// `0x1A00` TPDO1 mapping parameter (TPDO n at `+ n − 1`).
pub const TPDO_MAP_BASE: u16 = 0x1A00;
/// `0x603F` error code (U16).
pub const ERROR_CODE: u16 = 0x603F;
/// `0x6007` abort connection option code (I16).
pub const ABORT_CONNECTION_OPTION: u16 = 0x6007;
/// `0x6040` controlword (U16).
pub const CONTROLWORD: u16 = 0x6040;
/// `0x6041` statusword (U16).
pub const STATUSWORD: u16 = 0x6041;
/// `0x605A` quick stop option code (I16).
pub const QUICK_STOP_OPTION: u16 = 0x605A;
/// `0x6060` modes of operation (I8).
pub const MODES_OF_OPERATION: u16 = 0x6060;
/// `0x6061` modes of operation display (I8).
pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
/// `0x6064` position actual value (I32, increments).
pub const POSITION_ACTUAL: u16 = 0x6064;
/// `0x606C` velocity actual value (I32, increments/s).
pub const VELOCITY_ACTUAL: u16 = 0x606C;
/// `0x6071` target torque (I16, ‰ of rated torque).
pub const TARGET_TORQUE: u16 = 0x6071;
/// `0x6076` motor rated torque (U32, mNm).
pub const RATED_TORQUE: u16 = 0x6076;
/// `0x6077` torque actual value (I16, ‰ of rated torque).
pub const TORQUE_ACTUAL: u16 = 0x6077;
/// `0x608F` position encoder resolution (sub 1 increments / sub 2 motor revolutions).
pub const ENCODER_RESOLUTION: u16 = 0x608F;
/// `0x6091` gear ratio (sub 1 motor revolutions / sub 2 shaft revolutions).
pub const GEAR_RATIO: u16 = 0x6091;

/// `0x6502` supported drive modes (U32; bit 9 = cyclic synchronous torque).
pub const SUPPORTED_DRIVE_MODES: u16 = 0x6502;

/// CiA 402 device profile number, the low 16 bits of `0x1000`.
pub const DEVICE_PROFILE_402: u32 = 402;
