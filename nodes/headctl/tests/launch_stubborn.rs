//! `headctl launch` with a node that ignores SIGINT and SIGTERM and has a grandchild that ignores them
//! too (a shell script, so no DDS and no demo nodes needed): SIGINT to the launcher ends both with
//! SIGKILL after the grace period and names them; SIGKILL to the launcher leaves the guardian to end
//! them; what a node leaves behind when its own process exits is stopped too. Processes are checked by
//! pid (`kill(pid, 0)` and /proc, zombies count as gone); every deadline is generous, only lower bounds
//! are tight.

mod common;

use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};

use common::*;

/// The grace period the tests run with (`--shutdown-grace-s`).
const GRACE_S: &str = "1";
const GRACE: Duration = Duration::from_secs(1);
/// What the processes get beyond the grace period to be gone (a poll interval or two is enough).
const MARGIN: Duration = Duration::from_secs(5);
/// Far above what any step needs; only a hang reaches it.
const DEADLINE: Duration = Duration::from_secs(20);

/// Ignores SIGINT and SIGTERM, starts a grandchild that inherits the ignored signals, prints its pid,
/// then waits for it (`stay`) or exits 0 at once (`leave`).
fn stubborn_script(dir: &std::path::Path, then: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(format!("stubborn_{then}.sh"));
    let last = if then == "stay" { "wait" } else { "exit 0" };
    std::fs::write(
        &path,
        format!("#!/bin/sh\ntrap '' INT TERM\nsleep 600 &\necho \"grandchild $!\"\n{last}\n"),
    )
    .unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

/// A launch file with one node, `stubborn`, running the script; its own directory per test.
fn stubborn_launch(test: &str, then: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "headctl-launch-stubborn-{}-{test}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let script = stubborn_script(&dir, then);
    let path = dir.join("stubborn.yaml");
    std::fs::write(
        &path,
        format!(
            "launch:\n- node: {{exec: {}, name: stubborn}}\n",
            script.display()
        ),
    )
    .unwrap();
    path
}

/// The launcher on `file` with the test's grace period, and its captured output.
fn launch(file: &std::path::Path) -> (Child, Output) {
    let mut cmd = headctl(0);
    cmd.args([
        "launch",
        file.to_str().unwrap(),
        "--shutdown-grace-s",
        GRACE_S,
    ]);
    let mut child = spawn_piped(cmd);
    let out = Output::capture(&mut child);
    (child, out)
}

/// The node's pid and its grandchild's, from the launcher's output.
fn node_and_grandchild(out: &Output) -> (i32, i32) {
    let line = out
        .wait_for(DEADLINE, |l| l.starts_with("[stubborn-1] grandchild "))
        .unwrap_or_else(|| panic!("no grandchild line: {:#?}", out.snapshot()));
    let grandchild: i32 = line.rsplit(' ').next().unwrap().parse().unwrap();
    let node = out.started_pids("stubborn-1");
    assert_eq!(node.len(), 1, "{:#?}", out.snapshot());
    (node[0], grandchild)
}

/// Checks that both ignore SIGINT and SIGTERM and share a process group other than the launcher's;
/// returns that group (the guardian's pid).
fn check_stubborn(launcher: i32, node: i32, grandchild: i32) -> i32 {
    for pid in [node, grandchild] {
        assert!(process_alive(pid), "{pid} is not running");
        assert!(
            ignores_signal(pid, SIGINT) && ignores_signal(pid, SIGTERM),
            "{pid} does not ignore SIGINT and SIGTERM"
        );
    }
    let group = proc_stat(node).unwrap().1;
    assert_eq!(proc_stat(grandchild).unwrap().1, group);
    assert_ne!(group, proc_stat(launcher).unwrap().1);
    assert_ne!(
        group, node,
        "the group is led by the guardian, not by the node"
    );
    assert!(process_alive(group), "the guardian {group} is not running");
    group
}

#[test]
fn sigint_is_escalated_to_sigkill_for_a_node_and_grandchild_that_ignore_it() {
    let file = stubborn_launch("sigint", "stay");
    let (mut launcher, out) = launch(&file);
    let (node, grandchild) = node_and_grandchild(&out);
    let guardian = check_stubborn(launcher.id() as i32, node, grandchild);

    let t0 = Instant::now();
    signal(launcher.id() as i32, SIGINT);
    let status = wait_with_timeout(&mut launcher, DEADLINE);
    let launcher_exit = t0.elapsed();
    let gone = wait_all_gone(&[node, grandchild, guardian], DEADLINE);
    let all_gone = t0.elapsed();
    let lines = out.snapshot();
    assert!(
        gone.is_some(),
        "still running after {DEADLINE:?}: {lines:#?}"
    );
    assert!(status.success(), "{status:?} {lines:#?}");
    eprintln!(
        "SIGINT to the launcher (grace {GRACE:?}): launcher exited after {launcher_exit:?}, \
         node, grandchild and guardian gone after {all_gone:?}"
    );
    // Not before the grace period: SIGINT was ignored and only SIGKILL ended them.
    assert!(launcher_exit >= GRACE, "{launcher_exit:?} {lines:#?}");
    assert!(all_gone <= GRACE + MARGIN, "{all_gone:?} {lines:#?}");
    let escalation = lines
        .iter()
        .find(|l| {
            l.starts_with("[WARNING] [stubborn-1]: still running 1s after SIGINT: sending SIGKILL")
        })
        .unwrap_or_else(|| panic!("no escalation line: {lines:#?}"));
    for pid in [node, grandchild] {
        assert!(escalation.contains(&pid.to_string()), "{escalation}");
    }
    assert!(
        lines
            .iter()
            .any(|l| l
                == "[WARNING] [launch]: grace period of 1s over: killed stubborn-1 with SIGKILL"),
        "{lines:#?}"
    );
    assert!(
        lines.iter().any(|l| l.starts_with(&format!(
            "[ERROR] [stubborn-1]: process has died [pid {node}, signal SIGKILL"
        ))),
        "{lines:#?}"
    );
}

#[test]
fn sigkill_to_the_launcher_leaves_no_node_and_no_grandchild() {
    let file = stubborn_launch("sigkill", "stay");
    let (mut launcher, out) = launch(&file);
    let (node, grandchild) = node_and_grandchild(&out);
    let guardian = check_stubborn(launcher.id() as i32, node, grandchild);

    let t0 = Instant::now();
    signal(launcher.id() as i32, SIGKILL);
    wait_with_timeout(&mut launcher, DEADLINE);
    let gone = wait_all_gone(&[node, grandchild, guardian], DEADLINE);
    let lines = out.snapshot();
    let gone = gone.unwrap_or_else(|| panic!("still running after {DEADLINE:?}: {lines:#?}"));
    let all_gone = t0.elapsed();
    eprintln!(
        "SIGKILL to the launcher (grace {GRACE:?}): node, grandchild and guardian gone after {all_gone:?}"
    );
    // The guardian wrote to the launcher's stderr, which it inherited.
    let out_gone = out.wait_for(DEADLINE, |l| {
        l.starts_with("[WARNING] [stubborn-1]: the launcher is gone, 2 process(es) left")
    });
    assert!(out_gone.is_some(), "{lines:#?}");
    let killed = out.wait_for(DEADLINE, |l| {
        l.starts_with("[WARNING] [stubborn-1]: still running 1s after SIGTERM: sending SIGKILL")
    });
    assert!(killed.is_some(), "{:#?}", out.snapshot());
    // SIGTERM first, SIGKILL only after the grace period.
    assert!(gone >= GRACE, "{gone:?}");
    assert!(all_gone <= GRACE + MARGIN, "{all_gone:?}");
}

#[test]
fn what_a_node_leaves_in_its_group_is_stopped_when_it_exits() {
    let file = stubborn_launch("leave", "leave");
    let (mut launcher, out) = launch(&file);
    let t0 = Instant::now();
    let line = out
        .wait_for(DEADLINE, |l| l.starts_with("[stubborn-1] grandchild "))
        .unwrap_or_else(|| panic!("no grandchild line: {:#?}", out.snapshot()));
    let grandchild: i32 = line.rsplit(' ').next().unwrap().parse().unwrap();
    // The launcher waits for the guardian, which waits for the grandchild.
    let status = wait_with_timeout(&mut launcher, DEADLINE);
    let launcher_exit = t0.elapsed();
    let gone = wait_all_gone(&[grandchild], DEADLINE);
    let lines = out.snapshot();
    assert!(gone.is_some(), "{lines:#?}");
    assert!(status.success(), "{status:?} {lines:#?}");
    assert!(
        launcher_exit <= GRACE + MARGIN,
        "{launcher_exit:?} {lines:#?}"
    );
    eprintln!(
        "node exited leaving a grandchild that ignores SIGTERM (grace {GRACE:?}): launcher exited after {launcher_exit:?}"
    );
    assert!(
        lines.iter().any(|l| l.starts_with(&format!(
            "[WARNING] [stubborn-1]: its process exited, 1 process(es) left in its process group (pids {grandchild})"
        ))),
        "{lines:#?}"
    );
    assert!(
        lines.iter().any(|l| l.starts_with(
            "[WARNING] [stubborn-1]: still running 1s after SIGTERM: sending SIGKILL"
        )),
        "{lines:#?}"
    );
}
