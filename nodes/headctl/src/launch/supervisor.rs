//! Runs the nodes of a launch description as child processes and supervises them.
//!
//! Policy (documented in the README):
//! - every run of a node is its own process in its own process group, led by a guardian (see
//!   `guardian`): a terminal's Ctrl-C reaches only the launcher, which forwards it once to every node
//!   (ros2 launch delivers it twice: once from the terminal, once forwarded); when the launcher dies, by
//!   any means, the guardian stops the group (SIGTERM, SIGKILL after the grace period);
//! - signals go to the node's whole process group, so what a node started (a wrapper script's child)
//!   stops with it; when a node's own process exits, the guardian stops what it left in its group;
//! - SIGINT or SIGTERM to the launcher is forwarded to every node's group; groups with processes still
//!   running after the grace period (`Options::shutdown_grace`, `--shutdown-grace-s`) get SIGKILL, each
//!   named in a warning; a second signal sends SIGKILL at once. The launcher then exits 0;
//! - a `respawn: true` node is started again `respawn_delay` seconds after it exits, whatever its status;
//! - a node without respawn that exits 0 is done, the others keep running;
//! - a node without respawn that fails (non-zero status or killed by a signal) ends the launch: the
//!   others are stopped as on SIGINT and the launcher exits 1;
//! - when every node has exited (none waiting to respawn) the launcher exits 0.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use nix::errno::Errno;
use nix::sys::signal::Signal;

use super::file::{NodeSpec, Output};
use super::guardian::{Group, GUARDIAN_EXEC};
use super::procfs::{pid_list, process_table};

/// How often the supervisor looks at its children and at pending signals: the bound on how late it
/// reacts to a signal or an exit.
const POLL_INTERVAL: Duration = Duration::from_millis(20);
/// Floor between two starts of a respawning node, so one that dies at once does not spin a core.
const MIN_RESPAWN_INTERVAL: Duration = Duration::from_millis(100);
/// How long the launcher waits, after the last node exited, for the rest of their output.
const OUTPUT_DRAIN_TIMEOUT: Duration = Duration::from_millis(500);
/// How long the launcher waits, after SIGKILL, for the kernel to remove the processes (one in
/// uninterruptible sleep takes until its system call ends) before it exits without them.
const KILL_WAIT: Duration = Duration::from_secs(5);

pub struct Options {
    /// The grace period: between SIGINT/SIGTERM to a node's process group and SIGKILL to what is left
    /// of it (on shutdown, and by the guardian after the node's process or the launcher ended).
    pub shutdown_grace: Duration,
    /// Where `output: log|both` nodes write `<tag>.log`.
    pub log_dir: PathBuf,
}

struct Process {
    spec: NodeSpec,
    /// `talker-1`: name (else exec) and the 1-based position in the launch file; kept across respawns.
    tag: String,
    program: PathBuf,
    child: Option<Child>,
    /// The process group of `child`, led by its guardian.
    group: Option<Group>,
    /// Groups of ended runs whose guardian is still stopping what the run left behind.
    ended_groups: Vec<Group>,
    restart_at: Option<Instant>,
    last_start: Instant,
    log_file: Option<Arc<Mutex<File>>>,
    /// The threads copying output of this and earlier runs of the process.
    forwarders: Vec<std::thread::JoinHandle<()>>,
}

/// Finds `exec`: a path is used as given; a bare name is looked up in the directory of the running
/// headctl (the cargo target dir, where the project's node binaries are built), then on PATH.
pub fn find_executable(exec: &str) -> Result<PathBuf> {
    if exec.contains('/') {
        let p = PathBuf::from(exec);
        if is_executable(&p) {
            return Ok(p);
        }
        bail!("executable '{exec}' does not exist or is not executable");
    }
    let own_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf));
    let path_dirs = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .unwrap_or_default();
    own_dir
        .iter()
        .chain(path_dirs.iter())
        .map(|d| d.join(exec))
        .find(|p| is_executable(p))
        .with_context(|| {
            format!(
                "executable '{exec}' not found next to headctl ({}) nor on PATH",
                own_dir.as_deref().unwrap_or(Path::new("?")).display()
            )
        })
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    p.metadata()
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

/// Writes launcher messages as ros2 launch does: `[INFO] [launch]: ...` on stderr, each line in one
/// write: stderr is unbuffered, and `writeln!` writes every piece of the format on its own, so a
/// guardian's line (another process on the same stderr) landed inside one of these (CI:
/// `[[WARNING] ...` followed by `INFO] ...`).
fn say(level: &str, who: &str, msg: &str) {
    let line = format!("[{level}] [{who}]: {msg}\n");
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

pub fn run(nodes: Vec<NodeSpec>, options: Options) -> Result<i32> {
    let guardian = find_executable(GUARDIAN_EXEC)
        .context("the launcher needs it (cargo build -p headctl builds it next to headctl)")?;
    let mut processes = Vec::with_capacity(nodes.len());
    for (i, spec) in nodes.into_iter().enumerate() {
        let program = find_executable(&spec.exec).with_context(|| format!("node {}", i + 1))?;
        let base = spec.name.clone().unwrap_or_else(|| {
            Path::new(&spec.exec)
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
        let tag = format!("{base}-{}", i + 1);
        let log_file = match spec.output {
            Output::Screen => None,
            Output::Log | Output::Both => {
                std::fs::create_dir_all(&options.log_dir).with_context(|| {
                    format!("creating log directory {}", options.log_dir.display())
                })?;
                let path = options.log_dir.join(format!("{tag}.log"));
                let f =
                    File::create(&path).with_context(|| format!("creating {}", path.display()))?;
                Some(Arc::new(Mutex::new(f)))
            }
        };
        processes.push(Process {
            spec,
            tag,
            program,
            child: None,
            group: None,
            ended_groups: Vec::new(),
            restart_at: None,
            last_start: Instant::now(),
            log_file,
            forwarders: Vec::new(),
        });
    }
    if processes.is_empty() {
        say("WARNING", "launch", "the launch file starts no node");
        return Ok(0);
    }
    if processes.iter().any(|p| p.log_file.is_some()) {
        say(
            "INFO",
            "launch",
            &format!("node log files in {}", options.log_dir.display()),
        );
    }

    // The last signal received (0: none), stored by the handler, read by the loop below.
    let signal_received = Arc::new(AtomicUsize::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_usize(sig, Arc::clone(&signal_received), sig as usize)
            .context("installing the signal handler")?;
    }

    let grace = options.shutdown_grace;
    for p in processes.iter_mut() {
        start(p, &guardian, grace);
    }

    let mut failed = false;
    // The signal that began the shutdown and when its grace period ends.
    let mut shutdown: Option<(Signal, Instant)> = None;
    let mut killed_at: Option<Instant> = None;
    loop {
        let sig = signal_received.swap(0, Ordering::SeqCst);
        if sig != 0 {
            let signal = Signal::try_from(sig as i32).unwrap_or(Signal::SIGINT);
            if shutdown.is_none() {
                say(
                    "WARNING",
                    "launch",
                    &format!("{signal} received, stopping every node"),
                );
                shutdown = Some(begin_shutdown(&mut processes, signal, grace));
            } else if killed_at.is_none() {
                say(
                    "WARNING",
                    "launch",
                    &format!("second {signal}: killing every node now"),
                );
                kill_all(&processes);
                killed_at = Some(Instant::now());
            }
        }

        for p in processes.iter_mut() {
            let Some(child) = p.child.as_mut() else {
                continue;
            };
            let status = match child.try_wait() {
                Ok(Some(s)) => s,
                Ok(None) => continue,
                Err(e) => {
                    say(
                        "ERROR",
                        &p.tag,
                        &format!("cannot wait for the process: {e}"),
                    );
                    continue;
                }
            };
            let pid = child.id();
            p.child = None;
            if let Some(mut group) = p.group.take() {
                // The guardian stops whatever the run left in its group, then exits.
                group.release();
                p.ended_groups.push(group);
            }
            report_exit(p, pid, status);
            if shutdown.is_some() {
                continue;
            }
            if p.spec.respawn {
                let delay = Duration::from_secs_f64(p.spec.respawn_delay_s);
                let earliest = p.last_start + MIN_RESPAWN_INTERVAL;
                p.restart_at = Some((Instant::now() + delay).max(earliest));
            } else if !status.success() {
                failed = true;
                say(
                    "ERROR",
                    "launch",
                    &format!("{} failed and does not respawn: stopping the launch", p.tag),
                );
                shutdown = Some(begin_shutdown(&mut processes, Signal::SIGINT, grace));
                break;
            }
        }

        for p in processes.iter_mut() {
            p.ended_groups.retain_mut(|g| !g.reaped());
        }

        if shutdown.is_none() {
            let now = Instant::now();
            for p in processes.iter_mut() {
                if p.restart_at.is_some_and(|t| t <= now) {
                    p.restart_at = None;
                    say("INFO", &p.tag, "respawning");
                    start(p, &guardian, grace);
                }
            }
        }

        let running = processes
            .iter()
            .any(|p| p.child.is_some() || p.restart_at.is_some() || !p.ended_groups.is_empty());
        if !running {
            break;
        }
        if let Some((signal, deadline)) = shutdown {
            match killed_at {
                None if Instant::now() >= deadline => {
                    escalate(&processes, signal, grace);
                    killed_at = Some(Instant::now());
                }
                Some(t) if t.elapsed() >= KILL_WAIT => {
                    let left: Vec<&str> = processes
                        .iter()
                        .filter(|p| p.child.is_some() || !p.ended_groups.is_empty())
                        .map(|p| p.tag.as_str())
                        .collect();
                    say(
                        "ERROR",
                        "launch",
                        &format!(
                            "processes of {} still there {KILL_WAIT:?} after SIGKILL: exiting without them",
                            left.join(", ")
                        ),
                    );
                    break;
                }
                _ => {}
            }
        }
        std::thread::sleep(POLL_INTERVAL);
    }
    // Let the last lines of every node out. A grandchild that inherited a pipe may hold it open
    // forever, hence the bound.
    let drain_deadline = Instant::now() + OUTPUT_DRAIN_TIMEOUT;
    while processes
        .iter()
        .flat_map(|p| &p.forwarders)
        .any(|h| !h.is_finished())
        && Instant::now() < drain_deadline
    {
        std::thread::sleep(POLL_INTERVAL);
    }
    Ok(i32::from(failed))
}

/// Sends `signal` to the group of every running node; returns when the grace period ends. Groups of
/// ended runs are left to their guardians, which are stopping them already.
fn begin_shutdown(processes: &mut [Process], signal: Signal, grace: Duration) -> (Signal, Instant) {
    for p in processes.iter_mut() {
        p.restart_at = None;
        if let Some(group) = &p.group {
            signal_group(group, signal, &p.tag);
        }
    }
    (signal, Instant::now() + grace)
}

/// The end of the grace period: SIGKILL to every group, a warning for each node that still had
/// processes, naming them, and one listing those nodes.
fn escalate(processes: &[Process], signal: Signal, grace: Duration) {
    let table = process_table();
    let mut killed = Vec::new();
    for p in processes {
        let groups = || p.group.iter().chain(&p.ended_groups);
        let left: Vec<i32> = groups().flat_map(|g| g.members(&table)).collect();
        if !left.is_empty() {
            say(
                "WARNING",
                &p.tag,
                &format!(
                    "still running {grace:?} after {signal}: sending SIGKILL to its process group (pids {})",
                    pid_list(&left)
                ),
            );
            killed.push(p.tag.as_str());
        }
        // Every group, even one that looked empty: a process forked during the scan is in it too.
        for g in groups() {
            signal_group(g, Signal::SIGKILL, &p.tag);
        }
    }
    if !killed.is_empty() {
        say(
            "WARNING",
            "launch",
            &format!(
                "grace period of {grace:?} over: killed {} with SIGKILL",
                killed.join(", ")
            ),
        );
    }
}

fn kill_all(processes: &[Process]) {
    for p in processes {
        for g in p.group.iter().chain(&p.ended_groups) {
            signal_group(g, Signal::SIGKILL, &p.tag);
        }
    }
}

/// Signals a node's whole process group (a node started through a wrapper script stops too).
fn signal_group(group: &Group, signal: Signal, tag: &str) {
    match group.signal(signal) {
        // Nothing left to signal.
        Ok(()) | Err(Errno::ESRCH) => {}
        Err(e) => say("WARNING", tag, &format!("cannot send {signal}: {e}")),
    }
}

fn report_exit(p: &Process, pid: u32, status: ExitStatus) {
    let cmd = command_line(p);
    if status.success() {
        say(
            "INFO",
            &p.tag,
            &format!("process has finished cleanly [pid {pid}]"),
        );
    } else if let Some(code) = status.code() {
        say(
            "ERROR",
            &p.tag,
            &format!("process has died [pid {pid}, exit code {code}, cmd '{cmd}']"),
        );
    } else {
        let sig = status
            .signal()
            .and_then(|s| Signal::try_from(s).ok())
            .map(|s| s.to_string())
            .unwrap_or_else(|| "?".into());
        say(
            "ERROR",
            &p.tag,
            &format!("process has died [pid {pid}, signal {sig}, cmd '{cmd}']"),
        );
    }
}

fn command_line(p: &Process) -> String {
    std::iter::once(p.program.display().to_string())
        .chain(p.spec.command_args())
        .map(|a| shell_word(&a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `a` as a shell would need it: unchanged when it has only safe characters, else single-quoted.
pub fn shell_word(a: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c);
    if !a.is_empty() && a.chars().all(safe) {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// Starts a run of `p`: its guardian, then the node in the guardian's process group.
fn start(p: &mut Process, guardian: &Path, grace: Duration) {
    p.last_start = Instant::now();
    let mut group = match Group::spawn(guardian, &p.tag, grace) {
        Ok(g) => g,
        Err(e) => {
            say("ERROR", &p.tag, &format!("cannot start: {e:#}"));
            schedule_restart_after_failed_start(p);
            return;
        }
    };
    let mut cmd = Command::new(&p.program);
    cmd.args(p.spec.command_args())
        .envs(p.spec.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(group.pgid());
    match cmd.spawn() {
        Ok(mut child) => {
            say(
                "INFO",
                &p.tag,
                &format!("process started with pid [{}]", child.id()),
            );
            let to_screen = p.spec.output != Output::Log;
            p.forwarders.retain(|h| !h.is_finished());
            if let Some(out) = child.stdout.take() {
                p.forwarders.push(forward_lines(
                    out,
                    p.tag.clone(),
                    false,
                    to_screen,
                    p.log_file.clone(),
                ));
            }
            if let Some(err) = child.stderr.take() {
                p.forwarders.push(forward_lines(
                    err,
                    p.tag.clone(),
                    true,
                    to_screen,
                    p.log_file.clone(),
                ));
            }
            p.child = Some(child);
            p.group = Some(group);
        }
        Err(e) => {
            say(
                "ERROR",
                &p.tag,
                &format!("cannot start {}: {e}", p.program.display()),
            );
            group.release();
            p.ended_groups.push(group);
            schedule_restart_after_failed_start(p);
        }
    }
}

fn schedule_restart_after_failed_start(p: &mut Process) {
    if p.spec.respawn {
        p.restart_at = Some(
            Instant::now()
                + Duration::from_secs_f64(p.spec.respawn_delay_s).max(MIN_RESPAWN_INTERVAL),
        );
    }
}

/// Copies a child's stream line by line, each line prefixed with `[tag] `, to the launcher's stream of
/// the same kind and/or the node's log file. Bytes that are not UTF-8 are replaced, never dropped.
fn forward_lines(
    stream: impl Read + Send + 'static,
    tag: String,
    is_stderr: bool,
    to_screen: bool,
    log: Option<Arc<Mutex<File>>>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut reader = BufReader::new(stream);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match reader.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
            let text = String::from_utf8_lossy(&buf);
            let line = format!("[{tag}] {}\n", text.trim_end_matches(['\n', '\r']));
            if to_screen {
                // One write per line under the stream's lock, so lines of different nodes never interleave.
                let _ = if is_stderr {
                    std::io::stderr().lock().write_all(line.as_bytes())
                } else {
                    let mut out = std::io::stdout().lock();
                    out.write_all(line.as_bytes()).and_then(|_| out.flush())
                };
            }
            if let Some(f) = &log {
                if let Ok(mut f) = f.lock() {
                    let _ = f.write_all(line.as_bytes());
                }
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_words_are_quoted_only_when_needed() {
        assert_eq!(shell_word("__node:=talker"), "__node:=talker");
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), "'it'\\''s'");
        assert_eq!(shell_word("p:=[1]"), "'p:=[1]'");
        assert_eq!(shell_word(""), "''");
    }

    #[test]
    fn executables_resolve_by_path_or_name() {
        assert_eq!(
            find_executable("/bin/sh").unwrap(),
            PathBuf::from("/bin/sh")
        );
        assert!(find_executable("sh").unwrap().ends_with("sh"));
        let err = find_executable("headctl_no_such_node")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("'headctl_no_such_node' not found next to headctl"),
            "{err}"
        );
        assert!(find_executable("/nonexistent/x").is_err());
    }
}
