//! The guardian of a node's process group: what makes a node, with everything it started, go away when
//! the launcher dies by any means, SIGKILL included. This is the launcher's side; the guardian itself
//! is the small binary `headctl-launch-guardian` (`guardian_main.rs`), built next to headctl.
//!
//! Mechanism (Linux):
//! - before each run of a node the launcher starts a guardian as the leader of a new process group and
//!   then starts the node *into that group*. The group's id is the guardian's pid, which the kernel
//!   cannot give to another process while the guardian is alive or an unreaped zombie, so `killpg` on
//!   it never hits a stranger (the launcher reaps a guardian only after its node's process);
//! - the guardian's stdin is a pipe whose write end only the launcher holds (std opens it close-on-exec,
//!   so neither nodes nor other guardians inherit it). However the launcher ends, the kernel closes that
//!   end and the guardian reads end-of-file: it sends SIGTERM to its group, waits the grace period while
//!   any other member is left, then sends SIGKILL to the group (itself included);
//! - the launcher closes that pipe itself, after writing one byte to tell this case from its death,
//!   when the node's own process has exited, so whatever the node left in its group (a wrapper
//!   script's children) is stopped the same way;
//! - the guardian catches SIGINT, SIGTERM and SIGHUP (the launcher forwards SIGINT/SIGTERM to the whole
//!   group) and outlives them; only SIGKILL, which ends the group anyway, stops it. The launcher starts
//!   the node only once the guardian said its handlers are in place.
//!
//! Alternatives not taken: PR_SET_PDEATHSIG reaches only the direct child (a grandchild survives) and
//! fires on the death of the forking *thread*; a cgroup would also hold processes that left the group
//! with setsid/setpgid, but needs a delegated cgroup subtree, which a plain user session may not have.
//! A process that moves itself into another process group or session escapes the guardian.

use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;

use super::procfs::{members_besides_leader, ProcEntry};

/// The guardian's executable, looked up as node executables are (next to headctl, then on PATH).
pub const GUARDIAN_EXEC: &str = "headctl-launch-guardian";
/// The byte a guardian writes on stdout once its signal handlers are in place.
const READY: u8 = b'R';
/// The byte the launcher writes on the lifeline before it closes it because the node's process exited
/// (end-of-file without it: the launcher died).
const RELEASED: u8 = b'X';

/// A node's process group as the launcher holds it: the guardian leading it, and the write end of the
/// guardian's lifeline.
pub struct Group {
    guardian: Child,
    lifeline: Option<ChildStdin>,
}

impl Group {
    /// Starts a guardian (`program TAG GRACE_S`) and waits until it is ready, so a signal forwarded to
    /// its group cannot kill it.
    pub fn spawn(program: &Path, tag: &str, grace: Duration) -> Result<Group> {
        let mut guardian = Command::new(program)
            .arg(tag)
            .arg(grace.as_secs_f64().to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .with_context(|| format!("starting the guardian {}", program.display()))?;
        let mut ready = [0u8; 1];
        let handshake = guardian
            .stdout
            .take()
            .map(|mut out| out.read_exact(&mut ready));
        if !matches!(handshake, Some(Ok(()))) || ready[0] != READY {
            let _ = guardian.kill();
            let _ = guardian.wait();
            bail!("the guardian {} did not start", program.display());
        }
        let lifeline = guardian.stdin.take();
        Ok(Group { guardian, lifeline })
    }

    /// The process group id (the guardian's pid), for the node's `process_group`.
    pub fn pgid(&self) -> i32 {
        self.guardian.id() as i32
    }

    /// Signals every process of the group. Safe while this value exists: only [`Group::reaped`] reaps
    /// the guardian, and the value is dropped then.
    pub fn signal(&self, signal: Signal) -> nix::Result<()> {
        killpg(Pid::from_raw(self.pgid()), signal)
    }

    /// The live members of the group other than the guardian, from a `process_table`.
    pub fn members(&self, table: &[ProcEntry]) -> Vec<i32> {
        members_besides_leader(self.pgid(), table)
    }

    /// Closes the lifeline: the guardian stops what is left of the group and exits.
    pub fn release(&mut self) {
        if let Some(mut lifeline) = self.lifeline.take() {
            // Fails only when the guardian is gone already.
            let _ = lifeline.write_all(&[RELEASED]);
        }
    }

    /// True once the guardian has exited (and is now reaped): drop the value then.
    pub fn reaped(&mut self) -> bool {
        !matches!(self.guardian.try_wait(), Ok(None))
    }
}
