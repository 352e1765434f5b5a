//! Helpers of the DDS integration tests. They run inside a private network namespace (see README):
//! each test uses its own ROS_DOMAIN_ID and localhost-only discovery.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub fn headctl(domain_id: u16) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_headctl"));
    c.env("ROS_DOMAIN_ID", domain_id.to_string())
        .env("ROS_LOCALHOST_ONLY", "1");
    c
}

/// A binary built into the same target directory as headctl (where `headctl launch` finds it).
pub fn sibling_binary(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_BIN_EXE_headctl"))
        .parent()
        .unwrap()
        .to_path_buf();
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the demo nodes into the same target dir first (cargo build -p demo-nodes)",
        path.display()
    );
    path
}

/// Every line a child prints on stdout and stderr, collected by two threads.
pub struct Output {
    pub lines: Arc<Mutex<Vec<String>>>,
}

impl Output {
    pub fn capture(child: &mut Child) -> Output {
        let lines = Arc::new(Mutex::new(Vec::new()));
        fn pump(stream: impl Read + Send + 'static, lines: Arc<Mutex<Vec<String>>>) {
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    lines.lock().unwrap().push(line);
                }
            });
        }
        pump(child.stdout.take().unwrap(), Arc::clone(&lines));
        pump(child.stderr.take().unwrap(), Arc::clone(&lines));
        Output { lines }
    }

    pub fn snapshot(&self) -> Vec<String> {
        self.lines.lock().unwrap().clone()
    }

    /// Waits up to `timeout` for a line satisfying `pred`; returns it.
    pub fn wait_for(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(l) = self.snapshot().into_iter().find(|l| pred(l)) {
                return Some(l);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Every `process started with pid [N]` the launcher reported for `tag`.
    pub fn started_pids(&self, tag: &str) -> Vec<i32> {
        let marker = format!("[INFO] [{tag}]: process started with pid [");
        self.snapshot()
            .iter()
            .filter_map(|l| l.strip_prefix(&marker))
            .filter_map(|rest| rest.trim_end_matches(']').parse().ok())
            .collect()
    }
}

pub fn spawn_piped(mut cmd: Command) -> Child {
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

/// Waits for `child` to exit, at most `timeout`; kills it and panics when it does not.
pub fn wait_with_timeout(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub fn signal(pid: i32, sig: i32) {
    let rc = unsafe { libc_kill(pid, sig) };
    assert_eq!(rc, 0, "kill({pid}, {sig})");
}

pub fn process_exists(pid: i32) -> bool {
    unsafe { libc_kill(pid, 0) == 0 }
}

/// `pid` exists and is not a zombie (an orphan's zombie lingers until init reaps it, and
/// `kill(pid, 0)` still succeeds on it).
pub fn process_alive(pid: i32) -> bool {
    process_exists(pid) && proc_stat(pid).is_some_and(|(state, _)| !matches!(state, 'Z' | 'X'))
}

/// The state letter and the process group of `pid`, from /proc/PID/stat.
pub fn proc_stat(pid: i32) -> Option<(char, i32)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let mut fields = text[text.rfind(')')? + 1..].split_whitespace();
    let state = fields.next()?.chars().next()?;
    let _ppid = fields.next()?;
    Some((state, fields.next()?.parse().ok()?))
}

/// Whether `pid` ignores signal `sig` (the SigIgn mask of /proc/PID/status).
pub fn ignores_signal(pid: i32, sig: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            let mask = s
                .lines()
                .find_map(|l| l.strip_prefix("SigIgn:"))?
                .trim()
                .to_string();
            u64::from_str_radix(&mask, 16).ok()
        })
        .is_some_and(|mask| mask & (1 << (sig - 1)) != 0)
}

/// Polls until none of `pids` is alive, at most `timeout`; returns how long it took, None on timeout.
pub fn wait_all_gone(pids: &[i32], timeout: Duration) -> Option<Duration> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if !pids.iter().any(|&p| process_alive(p)) {
            return Some(t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

pub const SIGINT: i32 = 2;
pub const SIGKILL: i32 = 9;
pub const SIGTERM: i32 = 15;
