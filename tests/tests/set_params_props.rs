//! Property test over `set-params` (issue 12: "property tests over … parameters"): the
//! daemon's own check (`tdcimd::gateway::merge_params`, what the gateway runs before anything
//! reaches the RT thread) on the paper SCARA's configuration, over generated masks and values
//! (in range, at and past every bound, zero, negative, huge, tiny, NaN, ±inf). Every set is
//! either refused with `invalid-argument` and a message naming the joint, the parameter, its
//! value and the bound it breaks (the rate bounds, for TDC and TDCIM Mbar against the
//! configured inertia ranges, and the closed loop over those ranges, checked against this
//! file's own loop), or accepted; an accepted set breaks no bound, and the real
//! controller with it, stepping on a rigid inertia plant inside the configuration's
//! assumption (inertia = Mbar, the one the rate bounds are derived for), gives finite torques
//! within the torque limits in every cycle and an error bounded by the sampled loop's own
//! transient bound. Pure and in-process; `rejected_storm.rs` has the cases through the real
//! client.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use proptest::prelude::*;
use tdcim_control::{
    Compact, Controller, ControllerConfig, ControllerKind, StepInput, StepOutput, StepStatus,
};
use tdcim_shm_types::*;
use tdcim_tests::workspace_root;
use tdcimd::config::DaemonConfig;
use tdcimd::gateway::merge_params;

const NAMES: [&str; 2] = ["shoulder", "elbow"];

/// The paper SCARA's controller configuration and per-joint inertia ranges.
fn paper_config() -> (ControllerConfig, Vec<Option<[f64; 2]>>) {
    let config =
        DaemonConfig::load(&workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    let ranges = config.inertia_ranges();
    assert!(ranges.iter().all(Option::is_some), "{ranges:?}");
    (config.controller_config(), ranges)
}

/// Values for one parameter: mostly plausible, often extreme or not a number at all.
fn value(typical: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => typical.clone(),
        2 => (-12.0..12.0_f64).prop_map(|exponent| 10f64.powf(exponent)),
        1 => typical.prop_map(|value| -value),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(5e-324),
    ]
}

/// A gain pair near the rate bounds: `kd dt` and `kp dt^2` drawn around their limits.
fn gains() -> impl Strategy<Value = (f64, f64)> {
    prop_oneof![
        3 => (1e-3..2.1_f64, 0.0..1.05_f64).prop_map(|(kd_dt, kp_fraction)| {
            // kp dt^2 up to a little past 4 - 2 kd dt.
            let kp_dt2 = kp_fraction * (4.0 - 2.0 * kd_dt).max(0.0);
            (kd_dt * 1000.0, kp_dt2 * 1e6)
        }),
        1 => (value(1.0..100.0), value(1.0..1000.0)),
    ]
}

#[derive(Clone, Debug)]
struct Params {
    mask: u32,
    mbar: [f64; 2],
    kd: [f64; 2],
    kp: [f64; 2],
    torque_limit_nm: [f64; 2],
    tde_cutoff_hz: f64,
    controller: u32,
    n_joints: u16,
}

fn params() -> impl Strategy<Value = Params> {
    (
        (
            0u32..64,
            prop_oneof![20 => Just(0u32), 1 => (6u32..32).prop_map(|bit| 1u32 << bit)],
        ),
        [value(0.001..0.1), value(0.001..0.1)],
        [gains(), gains()],
        [value(1.0..50.0), value(1.0..50.0)],
        prop_oneof![2 => Just(0.0), 2 => 1.0..2000.0_f64, 1 => value(1.0..2000.0)],
        prop_oneof![8 => 0u32..3, 1 => 3u32..10],
        prop_oneof![20 => Just(2u16), 1 => 0u16..5],
    )
        .prop_map(
            |((mask, unknown_bit), mbar, gains, torque, cutoff, controller, n_joints)| Params {
                mask: mask | unknown_bit,
                mbar,
                kd: [gains[0].0, gains[1].0],
                kp: [gains[0].1, gains[1].1],
                torque_limit_nm: torque,
                tde_cutoff_hz: cutoff,
                controller,
                n_joints,
            },
        )
}

fn request(params: &Params) -> ClientRequest {
    let mut request = ClientRequest::new(RequestKind::SetParams, 0, params.n_joints);
    request.param_mask = params.mask;
    request.params.mbar[..2].copy_from_slice(&params.mbar);
    request.params.kd_per_s[..2].copy_from_slice(&params.kd);
    request.params.kp_per_s2[..2].copy_from_slice(&params.kp);
    request.params.torque_limit_nm[..2].copy_from_slice(&params.torque_limit_nm);
    request.params.tde_cutoff_hz = params.tde_cutoff_hz;
    request.params.controller = params.controller;
    request
}

/// Every bound a merged configuration breaks, as (joint or none, parameter, value) — the
/// oracle, written from `docs/safety.md`, not from the code under test.
fn violations(
    config: &ControllerConfig,
    ranges: &[Option<[f64; 2]>],
) -> Vec<(Option<usize>, &'static str, f64)> {
    let dt = 1e-3;
    let mut broken = Vec::new();
    for (joint_idx, joint) in config.joints[..config.n_joints].iter().enumerate() {
        if !(joint.mbar.is_finite() && joint.mbar > 0.0) {
            broken.push((Some(joint_idx), "mbar", joint.mbar));
        }
        // TDC and TDCIM: || I - M^-1 Mbar || < 1 over the range, i.e. 0 < mbar < 2 min.
        // An Mbar below about 1e-16 of the inertia is 0 to the norm's arithmetic
        // (`1 - mbar / max` rounds to 1), and refused as 0 would be.
        if let Some([min, max]) = ranges[joint_idx]
            && config.kind != ControllerKind::Pd
            && !(joint.mbar > 0.0 && joint.mbar < 2.0 * min && 1.0 - joint.mbar / max < 1.0)
        {
            broken.push((Some(joint_idx), "mbar", joint.mbar));
        }
        if !(joint.kd.is_finite() && joint.kd * dt > 0.0 && joint.kd * dt < 2.0) {
            broken.push((Some(joint_idx), "kd", joint.kd));
        }
        let kp_bound = 4.0 - 2.0 * joint.kd * dt;
        if !(joint.kp.is_finite() && joint.kp >= 0.0 && joint.kp * dt * dt < kp_bound) {
            broken.push((Some(joint_idx), "kp", joint.kp));
        }
        if joint.torque_limit_nm.is_nan() || joint.torque_limit_nm <= 0.0 {
            broken.push((Some(joint_idx), "torque_limit_nm", joint.torque_limit_nm));
        }
    }
    if let Some(cutoff_hz) = config.tde_cutoff_hz
        && !(cutoff_hz.is_finite() && cutoff_hz > 0.0)
    {
        broken.push((None, "tde_cutoff_hz", cutoff_hz));
    }
    // Only a set that breaks nothing else is run in closed loop over the inertia ranges (nine
    // inertias per range, geometric, both ends).
    if broken.is_empty() {
        for (joint_idx, joint) in config.joints[..config.n_joints].iter().enumerate() {
            let Some([min, max]) = ranges[joint_idx] else {
                continue;
            };
            if joint.kp == 0.0 {
                continue;
            }
            let unsettled = (0..9).any(|sample| {
                let inertia = min * (max / min).powf(sample as f64 / 8.0);
                closed_loop_residual(config, joint_idx, inertia) > 0.01
            });
            if unsettled {
                broken.push((Some(joint_idx), "mbar", joint.mbar));
            }
        }
    }
    broken
}

/// The closed-loop oracle (`docs/safety.md`, "Mbar against the plant"): joint `joint_idx` of
/// `config` alone, torque limit lifted, on a pure inertia with the torque held over the period
/// (exact for a pure inertia), 1 mrad off a held reference at rest, for
/// `clamp(20 time constants of s^2 + kd s + kp, 10 s, 60 s)`: the largest |e| over the last
/// tenth as a fraction of 1 mrad (infinite if it diverged).
fn closed_loop_residual(config: &ControllerConfig, joint_idx: usize, inertia_kg_m2: f64) -> f64 {
    let joint = config.joints[joint_idx];
    let discriminant = joint.kd * joint.kd - 4.0 * joint.kp;
    let time_constant_s = if discriminant >= 0.0 {
        1.0 / ((joint.kd - discriminant.sqrt()) / 2.0)
    } else {
        2.0 / joint.kd
    };
    let duration_s = (20.0 * time_constant_s).clamp(10.0, 60.0);
    let mut single = *config;
    single.n_joints = 1;
    single.joints[0] = joint;
    single.joints[0].torque_limit_nm = f64::INFINITY;
    let mut controller = Controller::new(single).unwrap();
    let dt = 1e-3;
    let n = (duration_s / dt).ceil() as usize;
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    input.dt = single.nominal_period;
    let (mut q, mut qd) = (-1e-3f64, 0.0f64);
    let mut tail: f64 = 0.0;
    for k in 0..n {
        input.now = tdcim_control::Nanos(1_000_000 * (k as u64 + 1));
        input.q_rad[0] = q;
        input.qd_rad_s[0] = qd;
        let _ = controller.step(&input, &mut output);
        let accel = output.tau_nm[0] / inertia_kg_m2;
        q += qd * dt + 0.5 * accel * dt * dt;
        qd += accel * dt;
        if !q.is_finite() {
            return f64::INFINITY;
        }
        if k >= n - n / 10 {
            tail = tail.max(q.abs());
        }
    }
    tail / 1e-3
}

/// What the request does to the paper configuration, by the wire protocol's definition.
fn merged(current: &ControllerConfig, params: &Params) -> ControllerConfig {
    let mut config = *current;
    for joint_idx in 0..2 {
        let joint = &mut config.joints[joint_idx];
        if params.mask & PARAM_MBAR != 0 {
            joint.mbar = params.mbar[joint_idx];
        }
        if params.mask & PARAM_KD != 0 {
            joint.kd = params.kd[joint_idx];
        }
        if params.mask & PARAM_KP != 0 {
            joint.kp = params.kp[joint_idx];
        }
        if params.mask & PARAM_TORQUE_LIMIT != 0 {
            joint.torque_limit_nm = params.torque_limit_nm[joint_idx];
        }
    }
    if params.mask & PARAM_TDE_CUTOFF != 0 {
        config.tde_cutoff_hz = (params.tde_cutoff_hz != 0.0).then_some(params.tde_cutoff_hz);
    }
    if params.mask & PARAM_CONTROLLER != 0 {
        config.kind = match params.controller {
            CONTROLLER_PD => ControllerKind::Pd,
            CONTROLLER_TDC => ControllerKind::Tdc,
            _ => ControllerKind::Tdcim,
        };
    }
    config
}

/// The refusal `message` is one of the documented forms and names a bound that `config`
/// really breaks (by the oracle).
fn check_refusal(
    message: &str,
    config: &ControllerConfig,
    ranges: &[Option<[f64; 2]>],
) -> Result<(), TestCaseError> {
    let broken = violations(config, ranges);
    if let Some(rest) = message.strip_prefix("tde_cutoff_hz = ") {
        let (_, _, value) = broken
            .iter()
            .find(|(joint, field, _)| joint.is_none() && *field == "tde_cutoff_hz")
            .ok_or_else(|| TestCaseError::fail(format!("{message}: the cut-off is valid")))?;
        prop_assert_eq!(
            rest,
            format!(
                "{} is invalid, expected a finite number > 0",
                Compact(*value)
            )
        );
        return Ok(());
    }
    let rest = message
        .strip_prefix("joint ")
        .ok_or_else(|| TestCaseError::fail(format!("unknown form: {message}")))?;
    let (name, rest) = rest
        .split_once(": ")
        .ok_or_else(|| TestCaseError::fail(format!("no joint name: {message}")))?;
    let joint_idx = NAMES
        .iter()
        .position(|known| *known == name)
        .ok_or_else(|| TestCaseError::fail(format!("unknown joint {name}: {message}")))?;
    let joint = &config.joints[joint_idx];
    let field = rest.split([' ', '=']).next().unwrap_or_default();
    prop_assert!(
        broken.iter().any(|(broken_joint, broken_field, _)| {
            *broken_joint == Some(joint_idx) && *broken_field == field
        }),
        "{message}: joint {name} {field} breaks no bound ({joint:?})"
    );
    let value = match field {
        "mbar" => joint.mbar,
        "kd" => joint.kd,
        "kp" => joint.kp,
        "torque_limit_nm" => joint.torque_limit_nm,
        other => return Err(TestCaseError::fail(format!("field {other}: {message}"))),
    };
    let value_text = Compact(value).to_string();
    if rest.starts_with(&format!("{field} = {value_text} is invalid, expected ")) {
        // `ControllerConfig::validate`: finiteness and sign.
        let allowed = match field {
            "mbar" => "a finite number > 0",
            "torque_limit_nm" => "a number > 0 (inf for none)",
            _ => "a finite number >= 0",
        };
        prop_assert!(rest.ends_with(allowed), "{message}");
    } else if field == "mbar" && rest.starts_with(&format!("mbar {value_text} with kd ")) {
        // `stability::check_closed_loop`: the oracle's own run at the inertia it names
        // leaves more than 1 % of the error.
        let inertia: f64 = rest
            .split("on an inertia of ")
            .nth(1)
            .and_then(|tail| tail.split(' ').next())
            .and_then(|number| number.parse().ok())
            .ok_or_else(|| TestCaseError::fail(format!("no inertia: {message}")))?;
        let [min, max] = ranges[joint_idx].unwrap();
        prop_assert!((min..=max).contains(&inertia), "{message}");
        let residual = closed_loop_residual(config, joint_idx, inertia);
        prop_assert!(
            residual > 0.01,
            "the oracle's loop settles ({residual}): {message}"
        );
        prop_assert!(
            rest.ends_with(
                "(the gains and Mbar are not stable together for every inertia in the range)"
            ),
            "{message}"
        );
    } else if field == "mbar" {
        // `stability::check_inertia_ranges`.
        let [min, max] = ranges[joint_idx].unwrap();
        let expected_start = format!("mbar {value_text} with inertia_kg_m2 [{min}, {max}]: ");
        prop_assert!(rest.starts_with(&expected_start), "{message}");
        let expected_end = format!("bound 0 < mbar < {} = 2 x the smallest inertia)", 2.0 * min);
        prop_assert!(rest.ends_with(&expected_end), "{message}");
        prop_assert!(
            config.kind != ControllerKind::Pd,
            "PD is not checked: {message}"
        );
    } else if field == "kd" {
        let product = Compact(joint.kd / 1000.0);
        let expected_start = format!("kd {value_text} with 1000 Hz: kd*dt = {product} ");
        prop_assert!(rest.starts_with(&expected_start), "{message}");
        prop_assert!(
            rest.ends_with(
                "must be > 0 (without damping the error never decays and a stop never reaches rest)"
            ) || rest
                .ends_with("exceeds 2.0 (the sampled error dynamics is unstable; bound kd < 2000)"),
            "{message}"
        );
    } else {
        let expected_start = format!(
            "kp {value_text} with 1000 Hz and kd {}: kp*dt^2 = {} exceeds 4 - 2*kd*dt = {}",
            Compact(joint.kd),
            Compact(joint.kp * 1e-3 * 1e-3),
            Compact(4.0 - 2.0 * joint.kd * 1e-3)
        );
        prop_assert!(rest.starts_with(&expected_start), "{message}");
        prop_assert!(rest.contains("bound kp < "), "{message}");
    }
    Ok(())
}

/// `sup_k ||A^k||_2` over `n` steps of the sampled error dynamics `x[k+1] = A x[k]`,
/// `A = [[1 - kp dt^2, dt (1 - kd dt)], [-kp dt, 1 - kd dt]]` on `x = (e, e')`.
fn transient_gain(kd: f64, kp: f64, dt: f64, n: usize) -> f64 {
    let a = [
        [1.0 - kp * dt * dt, dt * (1.0 - kd * dt)],
        [-kp * dt, 1.0 - kd * dt],
    ];
    let mut power = [[1.0, 0.0], [0.0, 1.0]];
    let mut worst: f64 = 1.0;
    for _ in 0..n {
        let p = power;
        power = [
            [
                a[0][0] * p[0][0] + a[0][1] * p[1][0],
                a[0][0] * p[0][1] + a[0][1] * p[1][1],
            ],
            [
                a[1][0] * p[0][0] + a[1][1] * p[1][0],
                a[1][0] * p[0][1] + a[1][1] * p[1][1],
            ],
        ];
        // The Frobenius norm bounds the 2-norm from above.
        let norm = power.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        worst = worst.max(norm);
    }
    worst
}

const CYCLES: usize = 3000;
/// Inertias a plant may have, kg m^2 (for the error bound of the closed loop).
const PLAUSIBLE_MBAR_KG_M2: std::ops::RangeInclusive<f64> = 1e-9..=1e6;
/// How far beyond A's transient bound a loop that has reached its torque limit may go.
const SATURATED_SLACK: f64 = 10.0;
const INITIAL_ERROR_RAD: [f64; 2] = [0.01, -0.02];

/// The closed loop: the controller with `config` on two decoupled rigid inertias equal to
/// Mbar, torque held over the period, semi-implicit Euler (what the rate bounds assume),
/// starting `INITIAL_ERROR_RAD` off a held reference at rest.
fn closed_loop(config: &ControllerConfig) -> Result<(), TestCaseError> {
    let dt = 1e-3;
    let mut controller = Controller::new(*config).unwrap();
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    let mut q = [0.0; 2];
    let mut qd = [0.0; 2];
    let mut tau = [0.0; 2];
    let mut saturated = [false; 2];
    // An Mbar of 1e308 is finite, > 0 and accepted, but `mbar * u` overflows: the step then
    // reports a non-finite torque and repeats the previous one (the daemon faults
    // `non-finite`, torque off). No plant has such an inertia, nor one of 1e-300 (whose
    // torques are subnormal); the error bound is checked for the plausible range only, the
    // torque bound always.
    let physical = config.joints[..2]
        .iter()
        .all(|joint| (PLAUSIBLE_MBAR_KG_M2).contains(&joint.mbar));
    let reference = [0.3, 1.5];
    for joint in 0..2 {
        q[joint] = reference[joint] - INITIAL_ERROR_RAD[joint];
    }
    let bounds: Vec<f64> = (0..2)
        .map(|joint| {
            let gains = &config.joints[joint];
            // Unsaturated, the error follows A exactly; 1 % and 1e-9 rad of float slack.
            transient_gain(gains.kd, gains.kp, dt, CYCLES) * INITIAL_ERROR_RAD[joint].abs() * 1.01
                + 1e-9
        })
        .collect();
    for step in 0..CYCLES {
        for joint in 0..2 {
            let qdd = tau[joint] / config.joints[joint].mbar;
            qd[joint] += qdd * dt;
            q[joint] += qd[joint] * dt;
        }
        input.now = tdcim_control::Nanos(step as u64 * 1_000_000);
        input.dt = tdcim_control::Nanos(1_000_000);
        input.q_rad[..2].copy_from_slice(&q);
        input.qd_rad_s[..2].copy_from_slice(&qd);
        input.q_des_rad[..2].copy_from_slice(&reference);
        let status = controller.step(&input, &mut output);
        prop_assert!(
            !physical || status != StepStatus::NonFiniteTorque,
            "cycle {step}: non-finite torque ({config:?})"
        );
        for joint in 0..2 {
            let limit = config.joints[joint].torque_limit_nm;
            let torque = output.tau_nm[joint];
            prop_assert!(
                torque.is_finite() && torque.abs() <= limit,
                "cycle {step}, joint {}: torque {torque} Nm, limit {limit} Nm ({config:?})",
                NAMES[joint]
            );
            tau[joint] = torque;
            // At the limit the loop is not linear: the error may exceed A's transient bound,
            // but not run away (the applied torque is what the estimate feeds back).
            saturated[joint] |= torque.abs() >= limit * (1.0 - 1e-9);
            let bound = if saturated[joint] {
                SATURATED_SLACK * bounds[joint]
            } else {
                bounds[joint]
            };
            let error = (reference[joint] - q[joint]).abs();
            prop_assert!(
                !physical || error <= bound,
                "cycle {step}, joint {}: error {error} rad beyond {bound} (saturated: {}) \
                 ({config:?})",
                NAMES[joint],
                saturated[joint]
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("SET_PARAMS_CASES").ok().and_then(|n| n.parse().ok()).unwrap_or(400), ..ProptestConfig::default() })]

    #[test]
    fn set_params_is_refused_naming_the_bound_or_runs_bounded(params in params()) {
        let (current, ranges) = paper_config();
        let names: Vec<String> = NAMES.iter().map(|name| name.to_string()).collect();
        let result = merge_params(&current, &names, &ranges, &request(&params));
        let known = PARAM_MBAR | PARAM_KD | PARAM_KP | PARAM_TORQUE_LIMIT | PARAM_TDE_CUTOFF
            | PARAM_CONTROLLER;
        let joint_fields = PARAM_MBAR | PARAM_KD | PARAM_KP | PARAM_TORQUE_LIMIT;
        let expected = merged(&current, &params);
        match result {
            Err((code, message)) => {
                prop_assert_eq!(code, REJECT_INVALID_ARGUMENT, "{}", message);
                if params.mask == 0 {
                    prop_assert_eq!(message, "param_mask is 0: nothing to change");
                } else if params.mask & !known != 0 {
                    prop_assert!(message.starts_with(&format!(
                        "param_mask {:#x} has unknown bits {:#x}", params.mask, params.mask & !known
                    )), "{}", message);
                } else if params.mask & joint_fields != 0 && params.n_joints != 2 {
                    prop_assert_eq!(message, format!(
                        "the request carries {} joints, the daemon drives 2", params.n_joints
                    ));
                } else if params.mask & PARAM_CONTROLLER != 0 && params.controller > 2 {
                    prop_assert_eq!(message, format!(
                        "controller {} is unknown, expected 0 (pd), 1 (tdc) or 2 (tdcim)",
                        params.controller
                    ));
                } else {
                    check_refusal(&message, &expected, &ranges)?;
                }
            }
            Ok(config) => {
                prop_assert!(params.mask != 0 && params.mask & !known == 0);
                prop_assert!(params.mask & joint_fields == 0 || params.n_joints == 2);
                prop_assert!(params.mask & PARAM_CONTROLLER == 0 || params.controller <= 2);
                let broken = violations(&config, &ranges);
                prop_assert!(broken.is_empty(), "accepted, but breaks {:?}", broken);
                prop_assert_eq!(config, expected);
                closed_loop(&config)?;
                // Accepted: the loop settles at both ends of each joint's inertia range.
                for joint_idx in 0..2 {
                    let joint = config.joints[joint_idx];
                    if let Some([min, max]) = ranges[joint_idx]
                        && joint.kp > 0.0
                    {
                        for inertia in [min, max] {
                            let residual = closed_loop_residual(&config, joint_idx, inertia);
                            prop_assert!(
                                residual <= 0.01,
                                "accepted, but joint {} keeps {residual} of its error on {inertia}",
                                NAMES[joint_idx]
                            );
                        }
                    }
                }
            }
        }
    }
}
