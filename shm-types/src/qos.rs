//! The quality of service of the plant's real-time services ([`SENSOR_SERVICE`](crate::SENSOR_SERVICE),
//! [`COMMAND_SERVICE`](crate::COMMAND_SERVICE)), in one place for everyone who creates them:
//! the plant simulator, the benchmark and the tests' plant stubs.

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::Service;
use iceoryx2::service::builder::publish_subscribe::Builder;

/// Nodes an RT service admits: the plant and the daemon, and one restarting node of each
/// while its stale node is being removed.
pub const RT_SERVICE_MAX_NODES: usize = 4;

/// The RT services' settings: one publisher and one subscriber, no history, a buffer of one
/// frame that the newest overwrites (safe overflow: only the newest sample matters and the
/// publisher never blocks), one sample borrowed at a time.
pub fn rt_service<T: Debug + ZeroCopySend, S: Service>(
    builder: Builder<T, (), S>,
) -> Builder<T, (), S> {
    builder
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(RT_SERVICE_MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
}
