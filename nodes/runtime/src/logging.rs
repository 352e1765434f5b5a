//! `log` macros to stderr (`[LEVEL] [node_name]: message`) and to `/rosout`, with a
//! throttle for warnings that would otherwise repeat at message rate.

use std::{
    cell::Cell,
    collections::HashMap,
    io::Write,
    sync::{Mutex, OnceLock},
    time::{Duration, Instant},
};

use log::{Level, LevelFilter, Log, Metadata, Record};
use ros2_client::{
    builtin_interfaces::Time as RosoutTime, dds::NodeLoggingHandle, log::LogLevel,
    rosout::RosoutRaw,
};

/// Crates whose records are shown only from `error` up (`warn` up at debug level; they log
/// every entity they create at `info`) and never sent to `/rosout` (publishing from inside the DDS stack could re-enter it).
const EXTERNAL_TARGETS: &[&str] = &[
    "rustdds",
    "ros2_client",
    "mio",
    "polling",
    "async_io",
    "speedy",
];

/// The process-wide logger of a node.
pub struct NodeLogger {
    logger_name: String,
    level: LevelFilter,
    stderr: bool,
    rosout: Mutex<Option<NodeLoggingHandle>>,
}

thread_local! {
    /// Set while this thread is inside `NodeLogger::log`, so a record logged by the DDS stack
    /// while it publishes to /rosout is not published again.
    static IN_LOGGER: Cell<bool> = const { Cell::new(false) };
}

static LOGGER: OnceLock<NodeLogger> = OnceLock::new();

fn is_external(target: &str) -> bool {
    EXTERNAL_TARGETS
        .iter()
        .any(|t| target == *t || target.starts_with(&format!("{t}::")))
}

fn rosout_level(level: Level) -> LogLevel {
    match level {
        Level::Error => LogLevel::Error,
        Level::Warn => LogLevel::Warn,
        Level::Info => LogLevel::Info,
        Level::Debug | Level::Trace => LogLevel::Debug,
    }
}

impl Log for NodeLogger {
    fn enabled(&self, metadata: &Metadata) -> bool {
        if is_external(metadata.target()) {
            // The DDS stack warns about routine things (large datagrams, ROS_DISTRO unset):
            // its warnings only with --log-level debug, its errors always.
            let external_max = if self.level >= LevelFilter::Debug {
                Level::Warn
            } else {
                Level::Error
            };
            metadata.level() <= external_max
        } else {
            metadata.level() <= self.level
        }
    }

    fn log(&self, record: &Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let reentered = IN_LOGGER.with(|f| f.replace(true));
        let message = record.args().to_string();
        if self.stderr {
            let level = match record.level() {
                Level::Error => "ERROR",
                Level::Warn => "WARN",
                Level::Info => "INFO",
                Level::Debug | Level::Trace => "DEBUG",
            };
            // One write per line so lines of several threads do not interleave.
            let line = format!("[{level}] [{}]: {message}\n", self.logger_name);
            let _ = std::io::stderr().lock().write_all(line.as_bytes());
        }
        if !reentered && !is_external(record.target()) {
            if let Ok(guard) = self.rosout.lock() {
                if let Some(handle) = guard.as_ref() {
                    handle.rosout_raw(
                        RosoutTime::now(),
                        rosout_level(record.level()),
                        &self.logger_name,
                        &message,
                        record.file().unwrap_or(""),
                        record.module_path().unwrap_or(""),
                        record.line().unwrap_or(0),
                    );
                }
            }
        }
        if !reentered {
            IN_LOGGER.with(|f| f.set(false));
        }
    }

    fn flush(&self) {
        let _ = std::io::stderr().flush();
    }
}

/// rcl's logger name for a node: the namespace and name joined with dots (`robot.talker`).
pub fn logger_name(node_name: &str, namespace: &str) -> String {
    let ns = namespace.trim_matches('/');
    if ns.is_empty() {
        node_name.to_owned()
    } else {
        format!("{}.{node_name}", ns.replace('/', "."))
    }
}

/// Install the logger (once per process; later calls keep the first one and return false).
pub fn install(logger_name: &str, level: LevelFilter, stderr: bool) -> bool {
    let logger = NodeLogger {
        logger_name: logger_name.to_owned(),
        level,
        stderr,
        rosout: Mutex::new(None),
    };
    if LOGGER.set(logger).is_err() {
        return false;
    }
    let installed = LOGGER.get().expect("just set");
    if log::set_logger(installed).is_ok() {
        log::set_max_level(level);
        true
    } else {
        false
    }
}

/// Start sending records to /rosout through this node's rosout writer.
pub fn attach_rosout(handle: NodeLoggingHandle) {
    if let Some(logger) = LOGGER.get() {
        if let Ok(mut slot) = logger.rosout.lock() {
            *slot = Some(handle);
        }
    }
}

/// Stop publishing to /rosout (before the node is dropped at shutdown).
pub fn detach_rosout() {
    if let Some(logger) = LOGGER.get() {
        if let Ok(mut slot) = logger.rosout.lock() {
            *slot = None;
        }
    }
}

/// Lets a repeated message through at most once per `period`, counting the ones it held back.
#[derive(Debug)]
pub struct Throttle {
    period: Duration,
    state: Mutex<HashMap<String, (Instant, u64)>>,
}

/// The default throttle period of DESIGN.md: a repeated warning at most once per second.
pub const DEFAULT_THROTTLE_PERIOD: Duration = Duration::from_secs(1);

impl Default for Throttle {
    fn default() -> Self {
        Self::new(DEFAULT_THROTTLE_PERIOD)
    }
}

impl Throttle {
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            state: Mutex::new(HashMap::new()),
        }
    }

    /// `Some(suppressed)` when a message under `key` may be logged now (with the number of
    /// repeats held back since the last one), `None` when it should be held back.
    pub fn check(&self, key: &str) -> Option<u64> {
        self.check_at(key, Instant::now())
    }

    /// [`Self::check`] at a given instant (for tests).
    pub fn check_at(&self, key: &str, now: Instant) -> Option<u64> {
        let mut state = self.state.lock().ok()?;
        match state.get_mut(key) {
            Some((last, suppressed)) if now.duration_since(*last) < self.period => {
                *suppressed += 1;
                None
            }
            Some((last, suppressed)) => {
                let held = *suppressed;
                *last = now;
                *suppressed = 0;
                Some(held)
            }
            None => {
                state.insert(key.to_owned(), (now, 0));
                Some(0)
            }
        }
    }

    /// Log `message` at `level` unless a message under `key` was logged less than a period
    /// ago; the next one that gets through says how many were suppressed.
    pub fn log(&self, level: Level, key: &str, message: std::fmt::Arguments) {
        if let Some(suppressed) = self.check(key) {
            if suppressed == 0 {
                log::log!(level, "{message}");
            } else {
                log::log!(level, "{message} ({suppressed} similar suppressed)");
            }
        }
    }
}

/// `warn_throttled!(throttle, "key", "fmt", args..)`: a warning at most once per period.
#[macro_export]
macro_rules! warn_throttled {
    ($throttle:expr, $key:expr, $($arg:tt)+) => {
        $throttle.log(::log::Level::Warn, $key, format_args!($($arg)+))
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn throttle_lets_one_through_per_period_and_counts_the_rest() {
        let t = Throttle::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(t.check_at("nan", t0), Some(0));
        assert_eq!(t.check_at("nan", t0 + Duration::from_millis(100)), None);
        assert_eq!(t.check_at("nan", t0 + Duration::from_millis(900)), None);
        assert_eq!(
            t.check_at("other", t0 + Duration::from_millis(900)),
            Some(0)
        );
        assert_eq!(t.check_at("nan", t0 + Duration::from_millis(1000)), Some(2));
        assert_eq!(t.check_at("nan", t0 + Duration::from_millis(1500)), None);
    }

    #[test]
    fn logger_names_follow_rcl() {
        assert_eq!(logger_name("talker", "/"), "talker");
        assert_eq!(logger_name("talker", "/robot/left"), "robot.left.talker");
    }
}
