//! Which live processes are in which process group, from /proc (Linux). Shared by the launcher and
//! its guardian binary.

/// One live process: its pid and process group.
pub struct ProcEntry {
    pub pid: i32,
    pub pgrp: i32,
}

/// Every live process of the system with its process group. Zombies are left out: they are dead, and
/// an orphan's zombie lingers until init reaps it.
pub fn process_table() -> Vec<ProcEntry> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<i32>().ok())
        .filter_map(|pid| {
            let (state, pgrp) = stat_state_pgrp(pid)?;
            // A zombie thread-group leader whose other threads still run is alive.
            let dead = matches!(state, 'Z' | 'X') && !has_other_threads(pid);
            (!dead).then_some(ProcEntry { pid, pgrp })
        })
        .collect()
}

/// The pids of `table` in process group `pgid`, its leader left out (the guardian leads the group).
pub fn members_besides_leader(pgid: i32, table: &[ProcEntry]) -> Vec<i32> {
    table
        .iter()
        .filter(|e| e.pgrp == pgid && e.pid != pgid)
        .map(|e| e.pid)
        .collect()
}

/// `1, 2, 3`.
pub fn pid_list(pids: &[i32]) -> String {
    pids.iter()
        .map(i32::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The state letter and the process group of `pid`, from `/proc/PID/stat`
/// (`pid (comm) state ppid pgrp ...`; `comm` may hold spaces and parentheses, hence the last `)`).
fn stat_state_pgrp(pid: i32) -> Option<(char, i32)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let mut fields = text[text.rfind(')')? + 1..].split_whitespace();
    let state = fields.next()?.chars().next()?;
    let _ppid = fields.next()?;
    let pgrp = fields.next()?.parse().ok()?;
    Some((state, pgrp))
}

fn has_other_threads(pid: i32) -> bool {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|d| d.count() > 1)
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_in_the_table_with_its_group() {
        let me = std::process::id() as i32;
        let table = process_table();
        let entry = table
            .iter()
            .find(|e| e.pid == me)
            .expect("own pid in /proc");
        let (state, pgrp) = stat_state_pgrp(me).unwrap();
        assert_eq!(entry.pgrp, pgrp);
        assert!(state != 'Z');
        assert_eq!(pid_list(&[3, 1]), "3, 1");
        let fake = [
            ProcEntry { pid: 10, pgrp: 10 },
            ProcEntry { pid: 11, pgrp: 10 },
            ProcEntry { pid: 12, pgrp: 12 },
        ];
        assert_eq!(members_besides_leader(10, &fake), vec![11]);
    }
}
