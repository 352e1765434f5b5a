//! Node time: the system clock, or `/clock` (rosgraph_msgs/Clock) when `use_sim_time` is true,
//! and a [`Rate`] that follows whichever is in use.

use std::{
    sync::{
        atomic::{AtomicBool, Ordering},
        Arc, Mutex,
    },
    time::{Duration, Instant},
};

use event_listener::Event;
use msgs::builtin_interfaces::msg::Time;

use crate::{lockstep::Lockstep, shutdown::Shutdown};

/// The node's clock. Cheap to clone; clones share the state.
#[derive(Clone, Default)]
pub struct Clock {
    inner: Arc<ClockInner>,
}

#[derive(Default)]
struct ClockInner {
    use_sim_time: AtomicBool,
    /// Latest `/clock` value, `None` until one arrives.
    sim_now: Mutex<Option<Time>>,
    ticked: Event,
}

fn system_now() -> Time {
    let since_epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time {
        sec: i32::try_from(since_epoch.as_secs()).unwrap_or(i32::MAX),
        nanosec: since_epoch.subsec_nanos(),
    }
}

impl Clock {
    /// A clock on system time.
    pub fn system() -> Self {
        Self::default()
    }

    /// A clock on simulated time (for tests and for the node handle when `use_sim_time`).
    pub fn simulated() -> Self {
        let c = Self::default();
        c.set_use_sim_time(true);
        c
    }

    pub fn set_use_sim_time(&self, on: bool) {
        self.inner.use_sim_time.store(on, Ordering::SeqCst);
        self.inner.ticked.notify(usize::MAX);
    }

    pub fn uses_sim_time(&self) -> bool {
        self.inner.use_sim_time.load(Ordering::SeqCst)
    }

    /// Feed a `/clock` sample. Time going backwards (a simulator reset) is taken as is.
    pub fn update_sim_time(&self, t: Time) {
        if let Ok(mut now) = self.inner.sim_now.lock() {
            *now = Some(t);
        }
        self.inner.ticked.notify(usize::MAX);
    }

    /// Current time: system time, or the last `/clock` value (zero before the first one,
    /// as in rclcpp) when `use_sim_time` is set.
    pub fn now(&self) -> Time {
        if self.uses_sim_time() {
            self.inner
                .sim_now
                .lock()
                .ok()
                .and_then(|t| t.clone())
                .unwrap_or_default()
        } else {
            system_now()
        }
    }

    /// Seconds since the epoch (or simulation start) as f64.
    pub fn now_secs(&self) -> f64 {
        self.now().as_secs_f64()
    }

    /// Sleep until `now() >= deadline` (in this clock's time). Returns false if `shutdown` was
    /// requested first.
    pub async fn sleep_until(&self, deadline: &Time, shutdown: &Shutdown) -> bool {
        use futures::FutureExt;
        loop {
            if shutdown.is_requested() {
                return false;
            }
            if self.uses_sim_time() {
                if self.now().as_nanos() >= deadline.as_nanos() {
                    return true;
                }
                let listener = self.inner.ticked.listen();
                if self.now().as_nanos() >= deadline.as_nanos() || !self.uses_sim_time() {
                    continue;
                }
                futures::select! {
                    _ = listener.fuse() => {}
                    _ = shutdown.wait().fuse() => return false,
                }
            } else {
                let remaining_ns = deadline.as_nanos() - system_now().as_nanos();
                if remaining_ns <= 0 {
                    return true;
                }
                // Wake up when the clock source is switched, too.
                let listener = self.inner.ticked.listen();
                futures::select! {
                    _ = smol::Timer::after(Duration::from_nanos(remaining_ns as u64)).fuse() => {}
                    _ = listener.fuse() => {}
                    _ = shutdown.wait().fuse() => return false,
                }
            }
        }
    }

    /// Sleep for `duration` of this clock's time.
    pub async fn sleep(&self, duration: Duration, shutdown: &Shutdown) -> bool {
        let deadline = Time::from_nanos(self.now().as_nanos() + duration.as_nanos() as i64);
        self.sleep_until(&deadline, shutdown).await
    }
}

/// A loop rate on a [`Clock`]: `while rate.sleep().await { ... }` runs at `hz` in system or
/// simulated time and stops at shutdown. A loop that overran its period starts the next one
/// at once and re-bases instead of bursting to catch up.
pub struct Rate {
    clock: Clock,
    shutdown: Shutdown,
    period_ns: i64,
    next_ns: Option<i64>,
    wall_start: Instant,
    /// In lockstep: the link and this loop's name; each new deadline is reported before the wait.
    lockstep: Option<(Arc<Lockstep>, String)>,
    reported_next_ns: Option<i64>,
    /// Lockstep: the first deadline is shifted by this much (see [`Rate::with_lockstep`]).
    offset_ns: i64,
}

impl Rate {
    /// `hz` must be positive and finite (declare it with a range); others are clamped to
    /// one period per hour so a bad value cannot spin.
    pub fn new(clock: Clock, shutdown: Shutdown, hz: f64) -> Self {
        const SLOWEST_PERIOD_NS: f64 = 3600.0e9;
        let period = if hz.is_finite() && hz > 0.0 {
            (1.0e9 / hz).min(SLOWEST_PERIOD_NS)
        } else {
            SLOWEST_PERIOD_NS
        };
        Self {
            clock,
            shutdown,
            period_ns: period.max(1.0) as i64,
            next_ns: None,
            wall_start: Instant::now(),
            lockstep: None,
            reported_next_ns: None,
            offset_ns: 0,
        }
    }

    /// Report each tick to a lockstep simulator as loop `loop_name` ([`crate::lockstep`]); the
    /// ticks are shifted by the node's `lockstep_offset_s`, so that a loop that consumes another's
    /// output never ticks at the same simulated instant as it (it would race the message).
    pub fn with_lockstep(mut self, lockstep: Arc<Lockstep>, loop_name: &str) -> Self {
        self.offset_ns = (lockstep.offset_s() * 1e9).round() as i64;
        self.lockstep = Some((lockstep, loop_name.to_owned()));
        self
    }

    /// Whether this rate reports to a lockstep simulator.
    pub fn in_lockstep(&self) -> bool {
        self.lockstep.is_some()
    }

    pub fn period(&self) -> Duration {
        Duration::from_nanos(self.period_ns as u64)
    }

    /// Wait for the next period. Returns false when shutdown was requested.
    pub async fn sleep(&mut self) -> bool {
        let now = self.clock.now().as_nanos();
        let next = match self.next_ns {
            None => now + self.period_ns + self.offset_ns,
            // Time jumped back (simulator reset) or we overran: re-base on now.
            Some(n) if n < now - self.period_ns || n > now + 2 * self.period_ns => {
                now + self.period_ns
            }
            Some(n) => n,
        };
        // Keep the deadline before awaiting: a loop that builds this future inside `select!` drops
        // it whenever a message wins the race, and the next call must wait for the same deadline,
        // not one period from then (with messages faster than the period it never ticked at all).
        self.next_ns = Some(next);
        // Lockstep: everything the loop does for times before `next` is done (this sleep is called
        // after the tick's work), so the simulator may advance to `next`. Sent once per deadline:
        // a loop that re-creates this future inside `select!` calls it again for the same one.
        if let Some((lockstep, name)) = &self.lockstep {
            if self.reported_next_ns != Some(next) {
                self.reported_next_ns = Some(next);
                lockstep.tick_done(name, Time::from_nanos(now), Time::from_nanos(next));
            } else if lockstep.has_published_notes() {
                // Samples published between ticks (in answer to a message): say so now, not with the
                // next tick, so the simulator waits for their receipt before it steps past them.
                lockstep.tick_done(name, Time::from_nanos(now), Time::from_nanos(next));
            }
        }
        let ok = self
            .clock
            .sleep_until(&Time::from_nanos(next), &self.shutdown)
            .await;
        if self.lockstep.is_some() {
            // The inputs of this instant (published before its /clock) may be in the node's readers
            // already: let a `select!` that races them against this tick take them first.
            smol::future::yield_now().await;
        }
        self.next_ns = Some(next + self.period_ns);
        ok
    }

    /// Wall time since the rate was created (for figures in logs).
    pub fn elapsed_wall(&self) -> Duration {
        self.wall_start.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_reads_clock_messages_and_zero_before_the_first() {
        let c = Clock::simulated();
        assert_eq!(c.now(), Time::default());
        c.update_sim_time(Time {
            sec: 12,
            nanosec: 5,
        });
        assert_eq!(
            c.now(),
            Time {
                sec: 12,
                nanosec: 5
            }
        );
        c.set_use_sim_time(false);
        assert!(
            c.now().sec > 1_600_000_000,
            "system time after switching back"
        );
    }

    #[test]
    fn rate_follows_sim_time() {
        const START_NS: i64 = 100_000_000_000;
        const STEP_NS: i64 = 50_000_000;
        let c = Clock::simulated();
        let s = Shutdown::new();
        c.update_sim_time(Time::from_nanos(START_NS));
        let mut rate = Rate::new(c.clone(), s.clone(), 10.0);
        // Advance /clock by half a period between polls: each tick needs exactly two steps,
        // and a sleeping Rate never wakes on wall time.
        let ticks = smol::block_on(async {
            let mut step = 0;
            let mut ticks = Vec::new();
            for _ in 0..5 {
                let sleeping = rate.sleep();
                futures::pin_mut!(sleeping);
                loop {
                    if let std::task::Poll::Ready(ok) = futures::poll!(sleeping.as_mut()) {
                        assert!(ok);
                        ticks.push(c.now().as_nanos());
                        break;
                    }
                    step += 1;
                    c.update_sim_time(Time::from_nanos(START_NS + STEP_NS * step));
                }
            }
            ticks
        });
        let expected: Vec<i64> = (1..=5).map(|i| START_NS + 2 * STEP_NS * i).collect();
        assert_eq!(ticks, expected);
    }

    #[test]
    fn a_dropped_sleep_keeps_its_deadline() {
        const START_NS: i64 = 100_000_000_000;
        const PERIOD_NS: i64 = 100_000_000;
        const STEP_NS: i64 = 10_000_000;
        let c = Clock::simulated();
        c.update_sim_time(Time::from_nanos(START_NS));
        let mut rate = Rate::new(c.clone(), Shutdown::new(), 10.0);
        // Like a `select!` loop whose message branch wins every 10 ms: each sleep is polled once,
        // dropped, and built again. The tick must still come one period after the start.
        let tick_ns = smol::block_on(async {
            for step in 1.. {
                let ready = {
                    let sleeping = rate.sleep();
                    futures::pin_mut!(sleeping);
                    futures::poll!(sleeping.as_mut()).is_ready()
                };
                if ready {
                    return c.now().as_nanos();
                }
                assert!(step < 100, "the rate never ticked");
                c.update_sim_time(Time::from_nanos(START_NS + STEP_NS * step));
            }
            unreachable!()
        });
        assert_eq!(tick_ns, START_NS + PERIOD_NS);
    }

    #[test]
    fn rate_on_system_time_and_shutdown_interrupts_sleep() {
        let s = Shutdown::new();
        let mut rate = Rate::new(Clock::system(), s.clone(), 100.0);
        let start = Instant::now();
        smol::block_on(async {
            for _ in 0..5 {
                assert!(rate.sleep().await);
            }
        });
        let elapsed = start.elapsed();
        assert!(elapsed >= Duration::from_millis(45), "{elapsed:?}");

        let mut slow = Rate::new(Clock::system(), s.clone(), 0.01);
        let s2 = s.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            s2.request();
        });
        let start = Instant::now();
        assert!(!smol::block_on(slow.sleep()));
        assert!(start.elapsed() < Duration::from_secs(5));
    }
}
