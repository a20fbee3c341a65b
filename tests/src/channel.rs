//! The process tests' side of the client channel: `tdcim_client`'s [`Daemon`], connected once
//! tdcimd serves, with the bounded waits and the panics (naming what was awaited) that a test
//! wants. One copy for every test that talks to a real daemon.

use std::time::{Duration, Instant};

use tdcim_client::channel::Daemon;
use tdcim_shm_types::{
    ClientRequest, ClientResponse, RequestKind, STATE_READY, STATE_RUNNING, StatusReport,
    TrajPoint, fault_name, state_name,
};

use crate::{ChildGuard, wait_until};

/// How long [`TestChannel::wait_state`] and [`TestChannel::wait_armed`] wait: a failure bound
/// (lockstep reaches every state in a fraction of a second).
const STATE_WAIT: Duration = Duration::from_secs(15);

/// The client's command channel to one test daemon.
pub struct TestChannel(pub Daemon);

impl TestChannel {
    /// Connects to `instance` and waits until tdcimd answers a status (a request sent before
    /// the daemon's server port exists is never answered); at most 30 s, then panics with
    /// `daemon`'s stderr.
    pub fn connect(instance: &str, daemon: &ChildGuard) -> TestChannel {
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = ClientRequest::new(RequestKind::Status, 0, 0);
        loop {
            if let Ok(mut channel) = Daemon::connect(instance, Duration::from_secs(10)) {
                let served = wait_until(deadline.saturating_duration_since(Instant::now()), || {
                    channel.call_within(status, Duration::from_secs(1)).is_ok()
                });
                if served {
                    return TestChannel(channel);
                }
            }
            assert!(
                Instant::now() < deadline,
                "tdcimd on `{instance}` never answered a status:\n{}",
                daemon.stderr()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends `request` and waits (bounded, 10 s) for the response.
    pub fn call(&mut self, request: ClientRequest) -> ClientResponse {
        self.0
            .call(request)
            .unwrap_or_else(|error| panic!("no response to {:?}: {error:#}", request.validate()))
    }

    /// Sends a request of `kind` with no payload (2 joints) and waits for the response; resent
    /// up to 10 times when unanswered within 1 s.
    pub fn request(&mut self, kind: RequestKind) -> ClientResponse {
        for _attempt in 0..10 {
            let request = ClientRequest::new(kind, 0, 2);
            if let Ok(response) = self.0.call_within(request, Duration::from_secs(1)) {
                return response;
            }
        }
        panic!("no response to {kind:?}");
    }

    /// The daemon's status (see [`TestChannel::request`]).
    pub fn status(&mut self) -> StatusReport {
        self.request(RequestKind::Status).status
    }

    /// Starts uploaded trajectory `id`; the response.
    pub fn start(&mut self, id: u32) -> ClientResponse {
        let mut start = ClientRequest::new(RequestKind::Start, 0, 0);
        start.trajectory_id = id;
        self.call(start)
    }

    /// Uploads `points` (2 joints) as trajectory `id` and commits it with `flags`; the
    /// commit's response (a rejected begin or chunk fails the test).
    pub fn upload(&mut self, id: u32, points: &[TrajPoint], flags: u32) -> ClientResponse {
        let (_, response) = self
            .0
            .upload_points(points, 2, id, flags)
            .unwrap_or_else(|error| panic!("upload: {error:#}"));
        response
    }

    /// Whether the daemon reports `state` within `timeout`.
    pub fn reaches_state(&mut self, state: u32, timeout: Duration) -> bool {
        wait_until(timeout, || self.status().state == state)
    }

    /// Waits until the loop holds or runs (lockstep finishes the 4.5 s circle in a fraction of
    /// a second, so either may be seen).
    pub fn wait_armed(&mut self) {
        let mut last = StatusReport::zeroed();
        let armed = wait_until(STATE_WAIT, || {
            last = self.status();
            last.state == STATE_READY || last.state == STATE_RUNNING
        });
        assert!(armed, "not armed: state {}", state_name(last.state));
    }

    /// Waits until the daemon reports `state` (and `fault_code`, if given); panics naming
    /// `what` and the last state seen.
    pub fn wait_state(&mut self, state: u32, fault_code: Option<u32>, what: &str) -> StatusReport {
        let mut last = StatusReport::zeroed();
        let reached = wait_until(STATE_WAIT, || {
            last = self.status();
            last.state == state && fault_code.is_none_or(|code| last.fault_code == code)
        });
        assert!(
            reached,
            "{what}: state {} fault {} instead of {} / {fault_code:?}",
            state_name(last.state),
            fault_name(last.fault_code),
            state_name(state)
        );
        last
    }
}
