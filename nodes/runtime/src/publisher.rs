//! A publisher that, in lockstep, tells the simulator which stamped samples it published (so the
//! simulator can wait until the loops that take them in have them; tests/sim/README.md, "Lockstep").
//! Off lockstep it is the `ros2_client` publisher and nothing more.

use std::ops::Deref;
use std::sync::Arc;

use ros2_client::WriteResult;

use crate::lockstep::Lockstep;

/// `ros2_client::Publisher` plus, in lockstep, a note of each stamped sample published.
pub struct Publisher<T: msgs::RosMessage> {
    inner: ros2_client::Publisher<T>,
    /// The topic as the simulator names it (resolved, without the leading '/').
    topic: String,
    lockstep: Option<Arc<Lockstep>>,
}

impl<T: msgs::RosMessage> Publisher<T> {
    pub(crate) fn new(
        inner: ros2_client::Publisher<T>,
        resolved_topic: &str,
        lockstep: Option<Arc<Lockstep>>,
    ) -> Self {
        Publisher {
            inner,
            topic: resolved_topic.trim_start_matches('/').to_owned(),
            lockstep,
        }
    }

    /// A publisher made outside a [`crate::RosNode`] (e.g. on a robot-side participant): never
    /// part of a lockstep.
    pub fn plain(inner: ros2_client::Publisher<T>) -> Self {
        Publisher {
            inner,
            topic: String::new(),
            lockstep: None,
        }
    }

    /// The `ros2_client` publisher (no lockstep notes).
    pub fn into_inner(self) -> ros2_client::Publisher<T> {
        self.inner
    }

    /// Publishes `message`; in lockstep a stamped message's (topic, stamp) goes with the node's next
    /// acknowledgement.
    pub fn publish(&self, message: T) -> WriteResult<(), T> {
        let stamp = match &self.lockstep {
            Some(_) => message.header_stamp().cloned(),
            None => None,
        };
        let result = self.inner.publish(message);
        if let (Some(lockstep), Some(stamp), Ok(())) = (&self.lockstep, stamp, &result) {
            lockstep.record_published(&self.topic, stamp);
        }
        result
    }
}

impl<T: msgs::RosMessage> Deref for Publisher<T> {
    type Target = ros2_client::Publisher<T>;

    fn deref(&self) -> &Self::Target {
        &self.inner
    }
}

/// In lockstep, a subscription whose samples the node's ticks must have seen: each sample taken in
/// is acknowledged (a receive loop, `/node:in/<topic>`), so the simulator does not step past a
/// stamp until it is in. Off lockstep it does nothing.
#[derive(Clone)]
pub struct Receipt {
    topic: String,
    lockstep: Option<Arc<Lockstep>>,
}

impl Receipt {
    pub(crate) fn new(resolved_topic: &str, lockstep: Option<Arc<Lockstep>>) -> Self {
        Receipt {
            topic: resolved_topic.trim_start_matches('/').to_owned(),
            lockstep,
        }
    }

    /// When `message` arrived, in node seconds: `now_s` free-running; in lockstep its header stamp
    /// (the simulator holds time at the stamp until it is taken in, so that is when it arrived, in
    /// every run — `now_s` could read one step early or late depending on which of /clock and the
    /// message the node happened to take first).
    pub fn arrival_secs<T: msgs::RosMessage>(&self, message: &T, now_s: f64) -> f64 {
        match (&self.lockstep, message.header_stamp()) {
            (Some(_), Some(stamp)) => f64::from(stamp.sec) + f64::from(stamp.nanosec) * 1e-9,
            _ => now_s,
        }
    }

    /// Hands `message` to `handle` with its arrival time (`arrival_secs`) and notes it taken in;
    /// what `handle` returns.
    pub fn take<T: msgs::RosMessage, R>(
        &self,
        message: &T,
        handle: impl FnOnce(f64) -> R,
        now_s: f64,
    ) -> R {
        let result = handle(self.arrival_secs(message, now_s));
        self.took(message);
        result
    }

    /// `message` was taken in (handled or dropped as invalid: either way the node has seen it).
    pub fn took<T: msgs::RosMessage>(&self, message: &T) {
        if let (Some(lockstep), Some(stamp)) = (&self.lockstep, message.header_stamp()) {
            lockstep.received(&self.topic, stamp.clone());
        }
    }
}
