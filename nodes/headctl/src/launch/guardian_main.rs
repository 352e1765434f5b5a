//! `headctl-launch-guardian TAG GRACE_S`: the guardian of one node's process group, started by
//! `headctl launch` before each run of a node (the mechanism: `launch/guardian.rs`). A binary of its
//! own, with std, nix and signal-hook only, so it starts in a millisecond and holds little memory.
//!
//! It leads its process group; it writes one byte on stdout once its handlers are in place, then reads
//! stdin (the launcher's lifeline) until end-of-file: the launcher closed it (after writing one byte)
//! because the node's process exited, or the launcher died. Then, if any other process is left in its
//! group: SIGTERM to the group, and SIGKILL to it (itself included) when one is still there after
//! GRACE_S.

#[path = "procfs.rs"]
mod procfs;

use std::io::{Read, Write};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;

use procfs::{members_besides_leader, pid_list, process_table};

/// How often the guardian looks whether its group is empty while it waits for it to stop.
const POLL: Duration = Duration::from_millis(50);
/// What the launcher waits for (`guardian::READY`).
const READY: u8 = b'R';
/// What the launcher writes before closing the lifeline when the node's process exited
/// (`guardian::RELEASED`).
const RELEASED: u8 = b'X';

fn say(tag: &str, msg: &str) {
    // One write per line, as the launcher's own messages, whose stderr this is.
    let line = format!("[WARNING] [{tag}]: {msg}\n");
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (tag, grace) = match args.as_slice() {
        [tag, grace] => match grace
            .parse::<f64>()
            .ok()
            .and_then(|g| Duration::try_from_secs_f64(g).ok())
        {
            Some(g) => (tag.clone(), g),
            None => {
                eprintln!("headctl-launch-guardian: GRACE_S must be seconds >= 0, got '{grace}'");
                return ExitCode::from(2);
            }
        },
        _ => {
            eprintln!("usage: headctl-launch-guardian TAG GRACE_S (started by headctl launch)");
            return ExitCode::from(2);
        }
    };
    // Caught with signal-hook's safe API (the flag is never read), so the guardian outlives the signals
    // the launcher forwards to the group.
    let caught = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&caught)) {
            eprintln!("headctl-launch-guardian: cannot install a signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    {
        let mut out = std::io::stdout().lock();
        if out.write_all(&[READY]).and_then(|_| out.flush()).is_err() {
            return ExitCode::from(1);
        }
    }
    // Returns at end-of-file: the launcher closed the lifeline, with RELEASED written before, or died
    // (the kernel closed it). read_to_end retries a read that a caught signal interrupted.
    let mut received = Vec::new();
    let _ = std::io::stdin().lock().read_to_end(&mut received);
    // Not from getppid(): a dying launcher's files are closed before its children are reparented.
    let why = if received.contains(&RELEASED) {
        "its process exited"
    } else {
        "the launcher is gone"
    };

    let me = std::process::id() as i32;
    let group = Pid::from_raw(me);
    let left = members_besides_leader(me, &process_table());
    if left.is_empty() {
        return ExitCode::SUCCESS;
    }
    say(
        &tag,
        &format!(
            "{why}, {} process(es) left in its process group (pids {}): sending SIGTERM, SIGKILL after {grace:?}",
            left.len(),
            pid_list(&left)
        ),
    );
    let _ = killpg(group, Signal::SIGTERM);
    let deadline = Instant::now() + grace;
    loop {
        std::thread::sleep(POLL);
        let left = members_besides_leader(me, &process_table());
        if left.is_empty() {
            return ExitCode::SUCCESS;
        }
        if Instant::now() >= deadline {
            say(
                &tag,
                &format!(
                    "still running {grace:?} after SIGTERM: sending SIGKILL to its process group (pids {})",
                    pid_list(&left)
                ),
            );
            // Ends the guardian too.
            let _ = killpg(group, Signal::SIGKILL);
            return ExitCode::SUCCESS;
        }
    }
}
