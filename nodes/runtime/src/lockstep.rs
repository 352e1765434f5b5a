//! Lockstep with a simulator: each loop of the node says how far it has got on `/lockstep/ack`
//! (head_msgs/LockstepAck), and a simulator in lockstep mode (tests/sim/README.md, "Lockstep")
//! advances `/clock` only when every loop has answered. A slow or loaded machine then gives the
//! same run, later.
//!
//! Two kinds of loop:
//! - periodic: a [`crate::Rate`] of a node started with `-p lockstep:=true` reports after each
//!   tick, by itself, that the work for every time before its next deadline is done;
//! - event: a loop that answers each sample of a topic (the point tracker's images) calls
//!   [`Lockstep::answered`] with the stamp of the sample it has just answered; a receive loop
//!   ([`crate::publisher::Receipt`]) is one that answers a sample by taking it in.
//!
//! Every acknowledgement also carries the stamped samples the node published since the previous
//! one ([`crate::publisher::Publisher`] notes them), so the simulator waits until their receive
//! loops have them before it steps on.
//!
//! With `lockstep` false (the default, and always on a real robot) nothing is published and no
//! loop changes its behaviour.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use msgs::builtin_interfaces::msg::Time;
use msgs::head_msgs::msg::LockstepAck;
use ros2_client::Publisher;

/// The parameter that turns lockstep on (read-only; needs `use_sim_time`).
pub const LOCKSTEP: &str = "lockstep";
/// The parameter giving the simulated seconds the simulator may run past a loop's deadline.
pub const LOCKSTEP_DEADLINE_S: &str = "lockstep_deadline_s";
/// Where acknowledgements go (absolute: one topic per graph, whatever the node's namespace).
pub const ACK_TOPIC: &str = "/lockstep/ack";
/// The parameter shifting this node's ticks in lockstep (simulated seconds).
pub const LOCKSTEP_OFFSET_S: &str = "lockstep_offset_s";
/// The largest `lockstep_offset_s` accepted.
pub const MAX_OFFSET_S: f64 = 1.0;
/// The largest `lockstep_deadline_s` accepted.
pub const MAX_DEADLINE_S: f64 = 10.0;
/// Published samples noted between two acknowledgements, at most.
pub const MAX_PUBLISHED_NOTES: usize = 1024;
/// Acknowledgements kept for a reader that matches late (a simulator drains them every step).
pub const ACK_QUEUE_DEPTH: usize = 100;

/// Reliable and transient local: the first acknowledgement of a loop, sent before discovery has
/// matched the simulator, still reaches it (a lost one would hold the lockstep start).
pub fn ack_qos() -> ros2_client::QosProfile {
    crate::qos::latched().history(ros2_client::qos::History::KeepLast {
        depth: ACK_QUEUE_DEPTH,
    })
}

/// A node's lockstep link: its acknowledgement writer and what each acknowledgement carries.
pub struct Lockstep {
    publisher: Publisher<LockstepAck>,
    node_fqn: String,
    deadline_s: f64,
    offset_s: f64,
    sent: AtomicU64,
    failed: AtomicU64,
    /// (topic, stamp) of the stamped samples published since the last acknowledgement.
    published: Mutex<Vec<(String, Time)>>,
}

impl Lockstep {
    pub(crate) fn new(
        publisher: Publisher<LockstepAck>,
        node_fqn: String,
        deadline_s: f64,
        offset_s: f64,
    ) -> Self {
        Self {
            publisher,
            node_fqn,
            deadline_s,
            offset_s,
            sent: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            published: Mutex::new(Vec::new()),
        }
    }

    /// How far this node's ticks are shifted in lockstep (simulated seconds).
    pub fn offset_s(&self) -> f64 {
        self.offset_s
    }

    /// The name a loop's acknowledgements carry: `/node:loop`.
    pub fn loop_name(&self, loop_name: &str) -> String {
        format!("{}:{loop_name}", self.node_fqn)
    }

    /// A periodic loop finished a tick at `done_at` and sleeps until `next_wake`.
    pub fn tick_done(&self, loop_name: &str, done_at: Time, next_wake: Time) {
        self.send(LockstepAck {
            loop_name: self.loop_name(loop_name),
            done_at,
            next_wake,
            trigger_topic: String::new(),
            answered_tick: 0,
            deadline_s: self.deadline_s,
            ..Default::default()
        });
    }

    /// An event loop answered the sample of `trigger_topic` stamped `stamp` (its outputs for it
    /// are published).
    pub fn answered(&self, loop_name: &str, trigger_topic: &str, stamp: Time) {
        self.send_answer(loop_name, trigger_topic, stamp, 0);
    }

    /// An event loop answered the sample of `trigger_topic` numbered `tick` (a topic whose
    /// samples carry a counter and no stamp, like unitree_hg/LowState); `now` is the node's time.
    pub fn answered_tick(&self, loop_name: &str, trigger_topic: &str, tick: u32, now: Time) {
        self.send_answer(loop_name, trigger_topic, now, tick);
    }

    fn send_answer(&self, loop_name: &str, trigger_topic: &str, done_at: Time, answered_tick: u32) {
        self.send(LockstepAck {
            loop_name: self.loop_name(loop_name),
            done_at,
            next_wake: Time::default(),
            trigger_topic: trigger_topic.trim_start_matches('/').to_owned(),
            answered_tick,
            deadline_s: self.deadline_s,
            ..Default::default()
        });
    }

    /// The receive loop of `topic` took in the sample stamped `stamp`.
    pub fn received(&self, topic: &str, stamp: Time) {
        let topic = topic.trim_start_matches('/');
        self.send_answer(&format!("in/{topic}"), topic, stamp, 0);
    }

    /// Whether published samples wait to be reported.
    pub fn has_published_notes(&self) -> bool {
        self.published
            .lock()
            .map(|p| !p.is_empty())
            .unwrap_or(false)
    }

    /// A stamped sample went out on `topic` (as the simulator names it); reported with the next
    /// acknowledgement.
    pub fn record_published(&self, topic: &str, stamp: Time) {
        if let Ok(mut published) = self.published.lock() {
            // A node that publishes but never acknowledges keeps only the newest notes.
            if published.len() >= MAX_PUBLISHED_NOTES {
                published.remove(0);
            }
            published.push((topic.to_owned(), stamp));
        }
    }

    /// Acknowledgements sent and failed so far.
    pub fn counts(&self) -> (u64, u64) {
        (
            self.sent.load(Ordering::Relaxed),
            self.failed.load(Ordering::Relaxed),
        )
    }

    fn send(&self, mut ack: LockstepAck) {
        if let Ok(mut published) = self.published.lock() {
            for (topic, stamp) in published.drain(..) {
                ack.published_topics.push(topic);
                ack.published_stamps.push(stamp);
            }
        }
        match self.publisher.publish(ack) {
            Ok(()) => {
                self.sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                // The simulator counts a loop that stops answering as missed; say why here.
                if self.failed.fetch_add(1, Ordering::Relaxed) == 0 {
                    log::warn!("lockstep: acknowledgement not sent: {e:?}");
                }
            }
        }
    }
}
