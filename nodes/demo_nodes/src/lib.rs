//! Demo nodes on `node-runtime`: `talker` and `pose_listener` (see README.md). The library
//! holds the pieces the binaries share with the tests.

/// The text the talker publishes for message number `count`.
pub fn talker_text(mode: &str, prefix: &str, count: u64) -> String {
    match mode {
        "plain" => prefix.to_owned(),
        "shout" => format!("{} {count}!", prefix.to_uppercase()),
        _ => format!("{prefix} {count}"),
    }
}

/// The talker's `mode` choices.
pub const TALKER_MODES: [&str; 3] = ["counter", "plain", "shout"];

#[cfg(test)]
mod tests {
    #[test]
    fn texts_per_mode() {
        assert_eq!(super::talker_text("counter", "hi", 3), "hi 3");
        assert_eq!(super::talker_text("plain", "hi", 3), "hi");
        assert_eq!(super::talker_text("shout", "hi", 3), "HI 3!");
    }
}
