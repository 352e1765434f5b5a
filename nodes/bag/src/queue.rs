//! The bounded queue between the recorder's DDS readers and its writer thread.
//!
//! Samples arrive on the DDS side at the publishers' pace; the writer thread turns them into chunks on
//! disk. When the disk stalls or is slower than the data, an unbounded queue would grow until the
//! recorder runs out of memory and is killed, losing the open chunk and the summary. This queue holds
//! at most [`QueueLimits::max_messages`] messages and [`QueueLimits::max_bytes`] payload bytes; a
//! message that does not fit is dropped at once and counted (the caller counts it per topic, the queue
//! counts them all), so the recording goes on and says exactly what it lost. Control items (a new
//! topic, another offered QoS) are never dropped: they are few and small, and the messages after them
//! need them.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Default message capacity of the recorder's queue. Ten thousand messages are 20 s of the 500 Hz
/// LowState stream, and far more than the RustDDS readers' own history (1000 samples per topic).
pub const DEFAULT_QUEUE_MAX_MESSAGES: usize = 10_000;

/// Default byte capacity of the recorder's queue (256 MiB of payload). At the load `bench_record.py`
/// records (a 640×480 rgb8 stream at 30 Hz, 27.6 MB/s, plus LowState at 500 Hz and targets at 30 Hz)
/// this bridges a disk stall of about 9 s before anything is dropped, while keeping the recorder's
/// memory bounded on the robot PC.
pub const DEFAULT_QUEUE_MAX_BYTES: usize = 256 << 20;

/// How much the queue may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueLimits {
    /// Messages waiting at most (at least 1).
    pub max_messages: usize,
    /// Payload bytes waiting at most. A message larger than this alone is still taken when the queue is
    /// empty, so an oversized message is recorded rather than always dropped.
    pub max_bytes: usize,
}

impl Default for QueueLimits {
    fn default() -> Self {
        QueueLimits {
            max_messages: DEFAULT_QUEUE_MAX_MESSAGES,
            max_bytes: DEFAULT_QUEUE_MAX_BYTES,
        }
    }
}

/// What became of a pushed message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pushed {
    Queued,
    /// The queue was full: the message was dropped and counted.
    Dropped,
    /// The receiving side is gone (the writer stopped): nothing more will be written.
    Closed,
}

/// What the queue did over its life, for the recorder's summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueStats {
    pub limits: Option<QueueLimits>,
    /// Messages dropped because the queue was full.
    pub dropped: u64,
    /// Payload bytes of the dropped messages.
    pub dropped_bytes: u64,
    /// The most messages and bytes that were waiting at one time.
    pub peak_messages: usize,
    pub peak_bytes: usize,
}

struct State<T> {
    items: VecDeque<(T, usize)>,
    messages: usize,
    bytes: usize,
    senders: usize,
    receiver_alive: bool,
    stats: QueueStats,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
}

impl<T> Shared<T> {
    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panic while holding the lock cannot leave the counters inconsistent (each update is a few
        // plain assignments), so a poisoned lock is still usable.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The sending side; clone it for each producer. The queue closes when every sender is dropped.
pub struct QueueSender<T> {
    shared: Arc<Shared<T>>,
}

/// The receiving side (one writer thread).
pub struct QueueReceiver<T> {
    shared: Arc<Shared<T>>,
}

/// A new queue with these limits.
pub fn bounded<T>(limits: QueueLimits) -> (QueueSender<T>, QueueReceiver<T>) {
    let limits = QueueLimits {
        max_messages: limits.max_messages.max(1),
        max_bytes: limits.max_bytes,
    };
    let shared = Arc::new(Shared {
        state: Mutex::new(State {
            items: VecDeque::new(),
            messages: 0,
            bytes: 0,
            senders: 1,
            receiver_alive: true,
            stats: QueueStats {
                limits: Some(limits),
                ..QueueStats::default()
            },
        }),
        ready: Condvar::new(),
    });
    (
        QueueSender {
            shared: shared.clone(),
        },
        QueueReceiver { shared },
    )
}

impl<T> QueueSender<T> {
    /// Queues a message of `bytes` payload bytes, or drops it (and counts it) when the queue is full.
    /// Never blocks.
    pub fn try_push(&self, item: T, bytes: usize) -> Pushed {
        let mut st = self.shared.lock();
        if !st.receiver_alive {
            return Pushed::Closed;
        }
        let limits = st.stats.limits.expect("set at creation");
        let full = st.messages >= limits.max_messages
            || (st.messages > 0 && st.bytes.saturating_add(bytes) > limits.max_bytes);
        if full {
            st.stats.dropped += 1;
            st.stats.dropped_bytes += bytes as u64;
            return Pushed::Dropped;
        }
        st.items.push_back((item, bytes));
        st.messages += 1;
        st.bytes += bytes;
        st.stats.peak_messages = st.stats.peak_messages.max(st.messages);
        st.stats.peak_bytes = st.stats.peak_bytes.max(st.bytes);
        drop(st);
        self.shared.ready.notify_one();
        Pushed::Queued
    }

    /// Queues a control item, whatever the limits (it does not count towards them). False when the
    /// receiving side is gone.
    pub fn push_control(&self, item: T) -> bool {
        let mut st = self.shared.lock();
        if !st.receiver_alive {
            return false;
        }
        st.items.push_back((item, CONTROL));
        drop(st);
        self.shared.ready.notify_one();
        true
    }

    pub fn stats(&self) -> QueueStats {
        self.shared.lock().stats
    }
}

/// Marks a control item in the queue (its "size"); messages carry their payload size.
const CONTROL: usize = usize::MAX;

impl<T> Clone for QueueSender<T> {
    fn clone(&self) -> Self {
        self.shared.lock().senders += 1;
        QueueSender {
            shared: self.shared.clone(),
        }
    }
}

impl<T> Drop for QueueSender<T> {
    fn drop(&mut self) {
        let mut st = self.shared.lock();
        st.senders -= 1;
        let last = st.senders == 0;
        drop(st);
        if last {
            self.shared.ready.notify_all();
        }
    }
}

/// What the receiver got.
#[derive(Debug, PartialEq, Eq)]
pub enum Popped<T> {
    Item(T),
    /// Nothing arrived within the timeout.
    Timeout,
    /// Every sender is gone and the queue is empty.
    Closed,
}

impl<T> QueueReceiver<T> {
    /// The next item, waiting up to `timeout` for one.
    pub fn pop_timeout(&self, timeout: Duration) -> Popped<T> {
        let deadline = Instant::now() + timeout;
        let mut st = self.shared.lock();
        loop {
            if let Some((item, bytes)) = st.items.pop_front() {
                if bytes != CONTROL {
                    st.messages -= 1;
                    st.bytes -= bytes;
                }
                return Popped::Item(item);
            }
            if st.senders == 0 {
                return Popped::Closed;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Popped::Timeout;
            }
            st = self
                .shared
                .ready
                .wait_timeout(st, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    pub fn stats(&self) -> QueueStats {
        self.shared.lock().stats
    }
}

impl<T> Drop for QueueReceiver<T> {
    fn drop(&mut self) {
        let mut st = self.shared.lock();
        st.receiver_alive = false;
        st.items.clear();
        st.messages = 0;
        st.bytes = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW: Duration = Duration::ZERO;

    #[test]
    fn a_full_queue_drops_and_counts_by_messages() {
        let (tx, rx) = bounded::<u32>(QueueLimits {
            max_messages: 3,
            max_bytes: 1 << 20,
        });
        let got: Vec<Pushed> = (0..5).map(|i| tx.try_push(i, 10)).collect();
        assert_eq!(
            got,
            vec![
                Pushed::Queued,
                Pushed::Queued,
                Pushed::Queued,
                Pushed::Dropped,
                Pushed::Dropped
            ]
        );
        let s = tx.stats();
        assert_eq!((s.dropped, s.dropped_bytes, s.peak_messages), (2, 20, 3));
        // Control items pass a full queue and keep their place in the order.
        assert!(tx.push_control(100));
        assert_eq!(rx.pop_timeout(NOW), Popped::Item(0));
        // One slot free again: the next message is taken.
        assert_eq!(tx.try_push(5, 10), Pushed::Queued);
        assert_eq!(tx.try_push(6, 10), Pushed::Dropped);
        let mut rest = Vec::new();
        while let Popped::Item(i) = rx.pop_timeout(NOW) {
            rest.push(i);
        }
        assert_eq!(rest, vec![1, 2, 100, 5]);
        assert_eq!(rx.stats().dropped, 3);
    }

    #[test]
    fn a_full_queue_drops_by_bytes_but_takes_one_oversized_message() {
        let (tx, rx) = bounded::<&str>(QueueLimits {
            max_messages: 100,
            max_bytes: 1000,
        });
        assert_eq!(tx.try_push("a", 600), Pushed::Queued);
        assert_eq!(tx.try_push("b", 600), Pushed::Dropped);
        assert_eq!(tx.try_push("c", 400), Pushed::Queued);
        assert_eq!(rx.pop_timeout(NOW), Popped::Item("a"));
        assert_eq!(rx.pop_timeout(NOW), Popped::Item("c"));
        // Empty: even a message above the byte limit is taken, so it is recorded, not always lost.
        assert_eq!(tx.try_push("huge", 5000), Pushed::Queued);
        assert_eq!(tx.try_push("d", 1), Pushed::Dropped);
        let s = tx.stats();
        assert_eq!((s.dropped, s.dropped_bytes, s.peak_bytes), (2, 601, 5000));
    }

    #[test]
    fn closes_when_the_senders_are_gone_after_draining() {
        let (tx, rx) = bounded::<u8>(QueueLimits::default());
        let tx2 = tx.clone();
        assert_eq!(tx.try_push(1, 1), Pushed::Queued);
        drop(tx);
        assert_eq!(tx2.try_push(2, 1), Pushed::Queued);
        assert_eq!(rx.pop_timeout(NOW), Popped::Item(1));
        assert_eq!(rx.pop_timeout(NOW), Popped::Item(2));
        assert_eq!(rx.pop_timeout(NOW), Popped::Timeout);
        assert_eq!(tx2.try_push(3, 1), Pushed::Queued);
        drop(tx2);
        // Closed only once what was queued is out.
        assert_eq!(rx.pop_timeout(NOW), Popped::Item(3));
        assert_eq!(rx.pop_timeout(Duration::from_secs(60)), Popped::Closed);
    }

    #[test]
    fn pushing_after_the_writer_stopped_says_closed_and_is_not_a_drop() {
        let (tx, rx) = bounded::<u8>(QueueLimits::default());
        drop(rx);
        assert_eq!(tx.try_push(1, 1), Pushed::Closed);
        assert!(!tx.push_control(2));
        assert_eq!(tx.stats().dropped, 0);
    }

    #[test]
    fn a_waiting_receiver_wakes_for_an_item_from_another_thread() {
        let (tx, rx) = bounded::<u8>(QueueLimits::default());
        let t = std::thread::spawn(move || {
            assert_eq!(tx.try_push(9, 1), Pushed::Queued);
        });
        // No timing is asserted: the wait is long enough never to end first.
        assert_eq!(rx.pop_timeout(Duration::from_secs(600)), Popped::Item(9));
        t.join().unwrap();
        assert_eq!(rx.pop_timeout(Duration::from_secs(600)), Popped::Closed);
    }
}
