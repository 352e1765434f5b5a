//! Alias bombs are refused within the budget; plain serde_yaml holds a hundred times more on the same file.

use hostile_input::{metered, MeteredAllocator};

#[global_allocator]
static ALLOCATOR: MeteredAllocator = MeteredAllocator;

/// Nine levels of nine aliases over a leaf of `leaf_len` bytes: 9^8 leaves if expanded.
fn alias_bomb(leaf_len: usize) -> String {
    let mut text = format!("a: &a [\"{}\"]\n", "x".repeat(leaf_len));
    for level in b'b'..=b'i' {
        let refs = vec![format!("*{}", (level - 1) as char); 9].join(",");
        text.push_str(&format!("{0}: &{0} [{refs}]\n", level as char));
    }
    text
}

#[test]
fn an_alias_bomb_is_refused_holding_no_more_than_the_budget() {
    for leaf_len in [3, 10_000] {
        let text = alias_bomb(leaf_len);
        let budget = bounded_yaml::budget_bytes(text.len());
        let (result, peak) = metered(|| bounded_yaml::value_from_str(&text));
        let e = result.expect_err("an alias bomb parsed");
        assert!(e.to_string().contains("expands beyond"), "{e}");
        // What the budget counts plus the parser's own buffers.
        assert!(
            peak <= budget + budget / 2,
            "leaf {leaf_len}: held {peak} bytes, budget {budget}"
        );
        if leaf_len == 10_000 {
            let (plain, plain_peak) = metered(|| serde_yaml::from_str::<serde_yaml::Value>(&text));
            assert!(plain.is_err(), "serde_yaml's own limit stops it too, later");
            assert!(
                plain_peak > 10 * peak,
                "serde_yaml held {plain_peak}, bounded {peak}"
            );
        }
    }
}

#[test]
fn anchors_within_the_budget_still_work() {
    let text = "defaults: &d {kp: 40.0, kd: 2.5}\nleft: *d\nright: *d\n";
    let v = bounded_yaml::value_from_str(text).unwrap();
    assert_eq!(v["left"]["kp"], serde_yaml::Value::from(40.0));
    assert_eq!(v["right"], v["defaults"]);
}
