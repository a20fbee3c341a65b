//! Pins the ABI: size, alignment and every field offset of every shared-memory type as literal
//! numbers, and checks that no type has an implicit padding hole.
//!
//! If one of these tests fails, the layout changed: bump `ABI_VERSION` and every `type_name`
//! suffix, then update the numbers here.

use core::mem::{align_of, offset_of, size_of, size_of_val};

use crate::*;

/// Asserts size, alignment and offsets, and that the field sizes add up to the size (no holes).
macro_rules! check_layout {
    ($ty:ty, $value:expr, size = $size:expr, align = $align:expr, { $($field:ident : $offset:expr),+ $(,)? }) => {{
        let value: $ty = $value;
        assert_eq!(size_of::<$ty>(), $size, "size of {}", stringify!($ty));
        assert_eq!(align_of::<$ty>(), $align, "alignment of {}", stringify!($ty));
        $(
            assert_eq!(
                offset_of!($ty, $field),
                $offset,
                "offset of {}::{}",
                stringify!($ty),
                stringify!($field)
            );
        )+
        let sum = 0 $(+ size_of_val(&value.$field))+;
        assert_eq!(sum, size_of::<$ty>(), "{} has implicit padding", stringify!($ty));
    }};
}

#[test]
fn frame_header_layout() {
    check_layout!(FrameHeader, FrameHeader::zeroed(), size = 8, align = 4, {
        magic: 0,
        abi_version: 4,
        n_joints: 6,
    });
}

#[test]
fn sensor_frame_layout() {
    check_layout!(SensorFrame, SensorFrame::zeroed(), size = 496, align = 8, {
        header: 0,
        seq: 8,
        monotonic_ns: 16,
        sim_time_ns: 24,
        applied_command_seq: 32,
        plant_status: 40,
        _reserved0: 44,
        joint_status: 48,
        q_rad: 112,
        qd_rad_s: 240,
        tau_measured_nm: 368,
    });
}

#[test]
fn command_frame_layout() {
    check_layout!(CommandFrame, CommandFrame::zeroed(), size = 184, align = 8, {
        header: 0,
        seq: 8,
        answers_seq: 16,
        period_ns: 24,
        sent_monotonic_ns: 32,
        mode: 40,
        flags: 44,
        joint_enable_mask: 48,
        _reserved0: 52,
        torque_nm: 56,
    });
}

#[test]
fn telemetry_frame_layout() {
    check_layout!(TelemetryFrame, TelemetryFrame::zeroed(), size = 1264, align = 8, {
        header: 0,
        cycle: 8,
        monotonic_ns: 16,
        sensor_seq: 24,
        wakeup_latency_ns: 32,
        sensor_wait_ns: 40,
        compute_ns: 48,
        overrun_count: 56,
        sensor_misses: 64,
        telemetry_drops: 72,
        state: 80,
        fault_code: 84,
        flags: 88,
        saturated_mask: 92,
        trajectory_id: 96,
        _reserved0: 100,
        trajectory_time_s: 104,
        q_rad: 112,
        qd_rad_s: 240,
        q_des_rad: 368,
        qd_des_rad_s: 496,
        qdd_des_rad_s2: 624,
        e_rad: 752,
        tau_nm: 880,
        hhat_nm: 1008,
        eps: 1136,
    });
}

#[test]
fn traj_point_layout() {
    check_layout!(TrajPoint, TrajPoint::zeroed(), size = 272, align = 8, {
        t_s: 0,
        q_rad: 8,
        qd_rad_s: 136,
        flags: 264,
        _reserved0: 268,
    });
}

#[test]
fn control_params_layout() {
    check_layout!(ControlParams, ControlParams::zeroed(), size = 528, align = 8, {
        mbar: 0,
        kd_per_s: 128,
        kp_per_s2: 256,
        torque_limit_nm: 384,
        tde_cutoff_hz: 512,
        controller: 520,
        _reserved0: 524,
    });
}

#[test]
fn client_request_layout() {
    check_layout!(ClientRequest, ClientRequest::zeroed(), size = 17976, align = 8, {
        header: 0,
        kind: 8,
        request_id: 12,
        trajectory_id: 16,
        chunk_index: 20,
        n_points: 24,
        total_points: 28,
        flags: 32,
        param_mask: 36,
        params: 40,
        points: 568,
    });
}

#[test]
fn status_report_layout() {
    check_layout!(StatusReport, StatusReport::zeroed(), size = 1360, align = 8, {
        state: 0,
        fault_code: 4,
        cycle: 8,
        overrun_count: 16,
        sensor_misses: 24,
        telemetry_drops: 32,
        trajectory_id: 40,
        trajectory_points: 44,
        flags: 48,
        recorder_path_len: 52,
        recorder_path: 56,
        joint_names: 184,
        max_trajectory_points: 696,
        _reserved0: 700,
        position_min_rad: 704,
        position_max_rad: 832,
        velocity_limit_rad_s: 960,
        acceleration_limit_rad_s2: 1088,
        csv_rows_lost: 1216,
        recorder_failures: 1224,
        jerk_limit_rad_s3: 1232,
    });
}

#[test]
fn client_response_layout() {
    check_layout!(ClientResponse, ClientResponse::zeroed(), size = 1648, align = 8, {
        header: 0,
        request_id: 8,
        kind: 12,
        outcome: 16,
        reject_code: 20,
        message_len: 24,
        _reserved0: 28,
        message: 32,
        status: 288,
    });
}

#[test]
fn magics_are_distinct_and_readable() {
    let magics = [
        SENSOR_MAGIC,
        COMMAND_MAGIC,
        TELEMETRY_MAGIC,
        REQUEST_MAGIC,
        RESPONSE_MAGIC,
    ];
    for (i, a) in magics.iter().enumerate() {
        assert_ne!(*a, 0);
        for b in &magics[i + 1..] {
            assert_ne!(a, b);
        }
    }
    assert_eq!(&SENSOR_MAGIC.to_ne_bytes(), b"TDSF");
}

#[test]
fn max_joints_matches_control_crate_value() {
    // tdcim-control's MAX_JOINTS is 16; this crate does not depend on it (see `MAX_JOINTS`).
    assert_eq!(MAX_JOINTS, 16);
}
