//! The gateway's trajectory upload: `UploadBegin` → `UploadChunk`s (consecutive
//! `chunk_index` from 0) → `UploadCommit`, assembled in a per-client session. Nothing reaches
//! the RT thread before a successful commit.
//!
//! Sessions are keyed by the client's port id (iceoryx2's `UniqueClientId`, one per
//! `tdcim-client` process) and the trajectory id, so concurrent uploads never see each other's
//! chunks. At most [`MAX_UPLOAD_SESSIONS`] are in progress; one more `UploadBegin` is refused
//! with `REJECT_BUSY` ("busy: N uploads in progress") unless a session has been idle for
//! [`UPLOAD_SESSION_IDLE`], which it then replaces. Sessions of clients that went away are
//! reclaimed ([`Upload::retain_clients`]). A session's staging buffer holds at most
//! `trajectory.max_points` points, so memory is bounded by sessions × capacity.
//!
//! A successful commit reports [`points_checksum`] of the staged points, so a client can
//! check that the daemon validated exactly what it sent.
//!
//! The commit fills an idle slot's preallocated [`JointSpline`] in place
//! ([`JointSpline::fill`] / [`JointSpline::splice`]): finite numbers, increasing time,
//! position, velocity and acceleration limits checked densely on the interpolated curve, and the
//! first point within `trajectory.start_tolerance_rad` of where the motion will start (then
//! replaced by that exact state, so the start is bumpless, or C2 for a queue or splice). A
//! rejected commit returns the slot to the idle list: whatever runs is untouched.
//!
//! `ClientRequest::flags` of `UploadCommit`: `tdcim_shm_types::UPLOAD_FLAG_QUEUE` and
//! `UPLOAD_FLAG_SPLICE` (re-exported here).

use std::time::{Duration, Instant};

use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{
    FillOptions, Interpolation, JointSpline, Knot, Limits, SpliceTiming, Start,
};
use tdcim_control::trajectory::ReferenceSample;
use tdcim_shm_types::{
    ClientRequest, MAX_POINTS_PER_CHUNK, POINT_FLAG_HAS_VELOCITY, REJECT_BUSY, REJECT_CAPACITY,
    REJECT_INVALID_ARGUMENT, REJECT_INVALID_TRAJECTORY, REJECT_UPLOAD_SEQUENCE, TrajPoint,
};

/// Most uploads in progress at once (each a client and a trajectory id).
pub const MAX_UPLOAD_SESSIONS: usize = 8;
/// A session without a request for this long may be replaced by a new upload when every
/// session is taken.
pub const UPLOAD_SESSION_IDLE: Duration = Duration::from_secs(10);

/// FNV-1a (64 bit) over the points in order: for each, the little-endian bytes of `t_s`,
/// `q_rad[..n_joints]`, and `qd_rad_s[..n_joints]` if it has `POINT_FLAG_HAS_VELOCITY`.
pub fn points_checksum(points: &[TrajPoint], n_joints: usize) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |value: f64| {
        for byte in value.to_bits().to_le_bytes() {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let n = n_joints.min(MAX_JOINTS);
    for point in points {
        eat(point.t_s);
        point.q_rad[..n].iter().for_each(|q| eat(*q));
        if point.flags & POINT_FLAG_HAS_VELOCITY != 0 {
            point.qd_rad_s[..n].iter().for_each(|qd| eat(*qd));
        }
    }
    hash
}

use crate::ring::{Handover, Reference, ReferenceSlot};

pub use tdcim_shm_types::{UPLOAD_FLAG_QUEUE, UPLOAD_FLAG_SPLICE};

/// Result of one upload step: an accept message, or a reject code and message.
pub type UploadResult = Result<String, (u32, String)>;

/// Per-joint limits an upload is checked against.
#[derive(Clone, Debug)]
pub struct UploadLimits {
    /// Joint names (for messages).
    pub joint_names: Vec<String>,
    /// `[min, max]` position per joint, rad.
    pub position_rad: Vec<[f64; 2]>,
    /// Velocity limit per joint, rad/s.
    pub velocity_rad_s: Vec<f64>,
    /// Acceleration limit per joint, rad/s² (`inf`: none).
    pub acceleration_rad_s2: Vec<f64>,
    /// Jerk limit per joint, rad/s³ (`inf`: none; `joints[].jerk_limit_rad_s3`, also the
    /// controlled stop's).
    pub jerk_rad_s3: Vec<f64>,
    /// Allowed distance of the first point from the measured position, rad.
    pub start_tolerance_rad: f64,
}

/// Staging state of uploads.
pub struct Upload {
    limits: UploadLimits,
    spline_limits: Limits,
    sessions: Vec<Session>,
    /// Staging buffers of ended sessions, for reuse.
    spare: Vec<Vec<TrajPoint>>,
    knots: Vec<Knot>,
    capacity: usize,
    committed: Option<(u32, u32)>,
    committed_slot: Option<Box<ReferenceSlot>>,
    last_checksum: u64,
}

/// Where the committed trajectory will start from.
// `After` is much larger than the others; a `CommitBase` only lives briefly on the gateway's
// stack.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum CommitBase<'a> {
    /// The loop holds still at these positions (Ready).
    AtRest([f64; MAX_JOINTS]),
    /// The trajectory follows a reference in this state (the end of a running one: queue).
    After(ReferenceSample),
    /// Splice onto `spline` (a copy of the running trajectory) with this timing.
    Splice(&'a JointSpline, SpliceTiming),
}

/// One upload in progress.
struct Session {
    client: u128,
    trajectory_id: u32,
    total_points: u32,
    next_chunk: u32,
    staging: Vec<TrajPoint>,
    last_request: Instant,
}

impl Upload {
    /// Preallocates room for `max_points` points.
    pub fn new(limits: UploadLimits, max_points: usize) -> Upload {
        let mut spline_limits = Limits::UNLIMITED;
        for joint_idx in 0..limits.joint_names.len().min(MAX_JOINTS) {
            let [lower, upper] = limits
                .position_rad
                .get(joint_idx)
                .copied()
                .unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
            spline_limits.q_min_rad[joint_idx] = lower;
            spline_limits.q_max_rad[joint_idx] = upper;
            spline_limits.qd_max_rad_s[joint_idx] = limits
                .velocity_rad_s
                .get(joint_idx)
                .copied()
                .unwrap_or(f64::INFINITY);
            spline_limits.qdd_max_rad_s2[joint_idx] = limits
                .acceleration_rad_s2
                .get(joint_idx)
                .copied()
                .unwrap_or(f64::INFINITY);
            spline_limits.jerk_max_rad_s3[joint_idx] = limits
                .jerk_rad_s3
                .get(joint_idx)
                .copied()
                .unwrap_or(f64::INFINITY);
        }
        spline_limits.start_tolerance_rad = limits.start_tolerance_rad;
        Upload {
            limits,
            spline_limits,
            sessions: Vec::with_capacity(MAX_UPLOAD_SESSIONS),
            spare: Vec::with_capacity(MAX_UPLOAD_SESSIONS),
            knots: Vec::with_capacity(max_points),
            capacity: max_points,
            committed: None,
            committed_slot: None,
            last_checksum: 0,
        }
    }

    fn find(&self, client: u128, trajectory_id: u32) -> Option<usize> {
        self.sessions
            .iter()
            .position(|session| session.client == client && session.trajectory_id == trajectory_id)
    }

    fn end_session(&mut self, idx: usize) {
        let mut session = self.sessions.swap_remove(idx);
        session.staging.clear();
        self.spare.push(session.staging);
    }

    /// Forgets `client`'s upload of `trajectory_id` (a commit refused before validation).
    pub fn discard(&mut self, client: u128, trajectory_id: u32) {
        if let Some(idx) = self.find(client, trajectory_id) {
            self.end_session(idx);
        }
    }

    /// Ends the sessions of clients not in `connected`; returns how many.
    pub fn retain_clients(&mut self, connected: &[u128]) -> usize {
        let mut n_ended = 0;
        let mut idx = 0;
        while idx < self.sessions.len() {
            if connected.contains(&self.sessions[idx].client) {
                idx += 1;
            } else {
                self.end_session(idx);
                n_ended += 1;
            }
        }
        n_ended
    }

    /// Uploads in progress.
    pub fn n_sessions(&self) -> usize {
        self.sessions.len()
    }

    /// [`points_checksum`] of the last successful commit's points.
    pub fn last_checksum(&self) -> u64 {
        self.last_checksum
    }

    /// Joint names, in order.
    pub fn joint_names(&self) -> &[String] {
        &self.limits.joint_names
    }

    /// The most points an upload may have (`trajectory.max_points`).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The limits uploads are checked against (as the spline module takes them).
    pub fn spline_limits(&self) -> &Limits {
        &self.spline_limits
    }

    /// The committed trajectory's id and point count, if any.
    pub fn committed(&self) -> Option<(u32, u32)> {
        self.committed
    }

    /// The slot of the committed trajectory `trajectory_id` (0: whichever is committed), if
    /// it is the committed one.
    pub fn take_committed_slot(&mut self, trajectory_id: u32) -> Option<Box<ReferenceSlot>> {
        match &self.committed_slot {
            Some(slot) if trajectory_id == 0 || slot.trajectory_id == trajectory_id => {
                self.committed = None;
                self.committed_slot.take()
            }
            _ => None,
        }
    }

    /// Keeps `slot` as the committed trajectory (a Start runs it); a previous one goes back to
    /// `idle_slots`.
    pub fn keep_committed(
        &mut self,
        slot: Box<ReferenceSlot>,
        idle_slots: &mut Vec<Box<ReferenceSlot>>,
    ) {
        self.committed = Some((slot.trajectory_id, slot.n_points));
        if let Some(old) = self.committed_slot.replace(slot) {
            idle_slots.push(old);
        }
    }

    /// The committed slot, if any (read only).
    pub fn committed_slot(&self) -> Option<&ReferenceSlot> {
        self.committed_slot.as_deref()
    }

    /// Gives every idle slot a spline of the full capacity (in the gateway, never in the RT
    /// thread).
    pub fn prepare_slot(&self, slot: &mut ReferenceSlot) {
        let n_joints = self.limits.joint_names.len();
        let fits = matches!(&slot.reference, Reference::Spline(spline)
            if spline.capacity() >= self.capacity && spline.n_joints() == n_joints);
        if !fits {
            slot.reference = Reference::Spline(JointSpline::with_capacity(self.capacity, n_joints));
        }
    }

    /// `UploadBegin` from `client` (a new begin of the same trajectory id restarts it).
    pub fn begin(
        &mut self,
        client: u128,
        request: &ClientRequest,
        n_joints: usize,
    ) -> UploadResult {
        self.discard(client, request.trajectory_id);
        if request.trajectory_id == 0 {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "trajectory_id must be nonzero".into(),
            ));
        }
        if request.header.n_joints as usize != n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                format!(
                    "the upload has {} joints, the daemon drives {n_joints} ({})",
                    request.header.n_joints,
                    self.limits.joint_names.join(", ")
                ),
            ));
        }
        let total = request.total_points as usize;
        if total < 2 || total > self.capacity {
            return Err((
                REJECT_CAPACITY,
                format!(
                    "{total} points, expected 2..={} (trajectory.max_points)",
                    self.capacity
                ),
            ));
        }
        if self.sessions.len() >= MAX_UPLOAD_SESSIONS {
            let now = Instant::now();
            let idle = self
                .sessions
                .iter()
                .enumerate()
                .filter(|(_, session)| {
                    now.duration_since(session.last_request) >= UPLOAD_SESSION_IDLE
                })
                .min_by_key(|(_, session)| session.last_request)
                .map(|(idx, _)| idx);
            match idle {
                Some(idx) => self.end_session(idx),
                None => {
                    return Err((
                        REJECT_BUSY,
                        format!(
                            "busy: {} uploads in progress (at most {MAX_UPLOAD_SESSIONS}); retry \
                             when one has finished",
                            self.sessions.len()
                        ),
                    ));
                }
            }
        }
        let mut staging = self.spare.pop().unwrap_or_default();
        staging.clear();
        staging.reserve_exact(total);
        self.sessions.push(Session {
            client,
            trajectory_id: request.trajectory_id,
            total_points: request.total_points,
            next_chunk: 0,
            staging,
            last_request: Instant::now(),
        });
        Ok(format!(
            "upload {} of {total} points begun; send chunks of up to {MAX_POINTS_PER_CHUNK} points",
            request.trajectory_id
        ))
    }

    /// `UploadChunk` from `client`.
    pub fn chunk(
        &mut self,
        client: u128,
        request: &ClientRequest,
        n_joints: usize,
    ) -> UploadResult {
        let Some(idx) = self.find(client, request.trajectory_id) else {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "no upload of trajectory {} in progress from this client (UploadBegin \
                     first)",
                    request.trajectory_id
                ),
            ));
        };
        let progress = &mut self.sessions[idx];
        progress.last_request = Instant::now();
        if request.chunk_index != progress.next_chunk {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "chunk {} out of order, expected chunk {}",
                    request.chunk_index, progress.next_chunk
                ),
            ));
        }
        if request.header.n_joints as usize != n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "joint count differs from UploadBegin".into(),
            ));
        }
        let points = request.valid_points();
        if progress.staging.len() + points.len() > progress.total_points as usize {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!("more points than the {} announced", progress.total_points),
            ));
        }
        progress.staging.extend_from_slice(points);
        progress.next_chunk += 1;
        Ok(format!(
            "{} of {} points staged",
            progress.staging.len(),
            progress.total_points
        ))
    }

    /// `UploadCommit`: checks the sequence, then fills an idle slot from the staged points,
    /// starting from `base`. On success the slot (handover [`Handover::Start`]) is returned
    /// for the caller to keep or hand over; on failure it goes back to `idle_slots`.
    pub fn commit(
        &mut self,
        client: u128,
        request: &ClientRequest,
        base: CommitBase<'_>,
        idle_slots: &mut Vec<Box<ReferenceSlot>>,
    ) -> Result<Box<ReferenceSlot>, (u32, String)> {
        let Some(idx) = self.find(client, request.trajectory_id) else {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "no upload of trajectory {} in progress from this client",
                    request.trajectory_id
                ),
            ));
        };
        let session = self.sessions.swap_remove(idx);
        let result = self.commit_session(&session, request, base, idle_slots);
        let mut staging = session.staging;
        staging.clear();
        self.spare.push(staging);
        result
    }

    // The slots are boxes because they move to the RT thread and back without reallocation.
    #[allow(clippy::vec_box)]
    fn commit_session(
        &mut self,
        progress: &Session,
        request: &ClientRequest,
        base: CommitBase<'_>,
        idle_slots: &mut Vec<Box<ReferenceSlot>>,
    ) -> Result<Box<ReferenceSlot>, (u32, String)> {
        if request.total_points != progress.total_points
            || progress.staging.len() != progress.total_points as usize
        {
            let staged = progress.staging.len();
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "commit of trajectory {} with {} points, but {staged} points of trajectory {} were staged",
                    request.trajectory_id, request.total_points, progress.trajectory_id
                ),
            ));
        }
        let Some(mut slot) = idle_slots.pop() else {
            return Err((
                tdcim_shm_types::REJECT_BUSY,
                "every trajectory slot is in use (running, queued and committed); retry later"
                    .into(),
            ));
        };
        self.prepare_slot(&mut slot);
        self.knots.clear();
        let mut any_velocity = false;
        for point in &progress.staging {
            let has_velocity = point.flags & POINT_FLAG_HAS_VELOCITY != 0;
            any_velocity |= has_velocity;
            self.knots.push(Knot {
                t_s: point.t_s,
                q_rad: point.q_rad,
                qd_rad_s: has_velocity.then_some(point.qd_rad_s),
                qdd_rad_s2: None,
            });
        }
        let options = FillOptions {
            interpolation: if any_velocity {
                Interpolation::Quintic
            } else {
                Interpolation::CubicAtRest
            },
            knot_joints: usize::from(request.header.n_joints),
        };
        let Reference::Spline(spline) = &mut slot.reference else {
            idle_slots.push(slot);
            return Err((
                tdcim_shm_types::REJECT_INTERNAL,
                "trajectory slot without a spline".into(),
            ));
        };
        let limits = &self.spline_limits;
        let result = match base {
            CommitBase::AtRest(q_rad) => {
                spline.fill(&self.knots, limits, &options, &Start::AtRest { q_rad })
            }
            CommitBase::After(state) => {
                spline.fill(&self.knots, limits, &options, &Start::State(state))
            }
            CommitBase::Splice(current, timing) => {
                spline.splice(current, timing, &self.knots, limits, &options)
            }
        };
        if let Err(reject) = result {
            let message = format!(
                "trajectory {}: {}",
                request.trajectory_id,
                reject.named(&self.limits.joint_names)
            );
            idle_slots.push(slot);
            return Err((REJECT_INVALID_TRAJECTORY, message));
        }
        slot.trajectory_id = request.trajectory_id;
        slot.n_points = request.total_points;
        slot.handover = Handover::Start;
        self.last_checksum =
            points_checksum(&progress.staging, usize::from(request.header.n_joints));
        Ok(slot)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use tdcim_shm_types::{ClientRequest, RequestKind};

    /// Uploads `points` (one chunk) as trajectory 7 from client 1 and commits it from rest at
    /// the first point.
    fn upload(upload: &mut Upload, points: &[(f64, [f64; 2])]) -> Result<(), (u32, String)> {
        let mut request = ClientRequest::new(RequestKind::UploadBegin, 1, 2);
        request.trajectory_id = 7;
        request.total_points = points.len() as u32;
        upload.begin(1, &request, 2)?;
        request.kind = RequestKind::UploadChunk as u32;
        request.n_points = points.len() as u32;
        for (slot, (t_s, q_rad)) in request.points.iter_mut().zip(points) {
            slot.t_s = *t_s;
            slot.q_rad[..2].copy_from_slice(q_rad);
        }
        upload.chunk(1, &request, 2)?;
        request.kind = RequestKind::UploadCommit as u32;
        let mut q_start = [0.0; MAX_JOINTS];
        q_start[..2].copy_from_slice(&points[0].1);
        let mut idle_slots = vec![Box::new(ReferenceSlot::empty())];
        upload
            .commit(1, &request, CommitBase::AtRest(q_start), &mut idle_slots)
            .map(|_| ())
    }

    fn limits(jerk_rad_s3: [f64; 2]) -> UploadLimits {
        UploadLimits {
            joint_names: vec!["shoulder".into(), "elbow".into()],
            position_rad: vec![[-2.5, 2.5]; 2],
            velocity_rad_s: vec![2.0; 2],
            acceleration_rad_s2: vec![f64::INFINITY; 2],
            jerk_rad_s3: jerk_rad_s3.to_vec(),
            start_tolerance_rad: 0.01,
        }
    }

    /// `joints[].jerk_limit_rad_s3` bounds uploads too: on main only the stop used it, and a
    /// trajectory beyond the configured jerk (here 67.2 against 60 rad/s^3) was accepted.
    #[test]
    fn an_upload_beyond_the_jerk_limit_is_refused_with_the_point_and_the_value() {
        // Rest to rest, 0.2 rad in 0.5 s and back: cubic at rest, jerk up to 67.2 rad/s^3.
        let points = [(0.0, [0.0, 0.0]), (0.5, [0.0, 0.2]), (1.0, [0.0, 0.0])];
        let mut unlimited = Upload::new(limits([f64::INFINITY; 2]), 16);
        upload(&mut unlimited, &points).unwrap();
        let mut limited = Upload::new(limits([f64::INFINITY, 60.0]), 16);
        assert_eq!(limited.spline_limits().jerk_max_rad_s3[1], 60.0);
        let (code, message) = upload(&mut limited, &points).unwrap_err();
        assert_eq!(code, REJECT_INVALID_TRAJECTORY);
        assert_eq!(
            message,
            "trajectory 7: point 0, joint elbow: jerk 67.2 rad/s^3 exceeds limit 60.0 rad/s^3"
        );
        // Within the limit: accepted.
        let mut loose = Upload::new(limits([f64::INFINITY, 70.0]), 16);
        upload(&mut loose, &points).unwrap();
    }
}
