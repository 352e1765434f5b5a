//! Property test of the parameter-file parser (issue #19): the shipped parameter files with bytes flipped,
//! pieces cut or inserted, and YAML's alias bomb, load or fail with a `ParamError`, never panic, and hold a
//! bounded multiple of the file.

use hostile_input::{check_text_parser, metered, MeteredAllocator};
use node_runtime::params::ParamsFile;

#[global_allocator]
static ALLOCATOR: MeteredAllocator = MeteredAllocator;

const SIM_PARAMS: &str = include_str!("../../../launch_configs/params/sim.yaml");
const G1_PARAMS: &str = include_str!("../../../launch_configs/params/g1.yaml");

fn memory_bound_bytes(n: usize) -> usize {
    512 * n + (4 << 20)
}

fn parse_metered(text: &str) -> (bool, usize) {
    let (r, peak) = metered(|| ParamsFile::parse("damaged.yaml", text));
    (r.is_ok(), peak)
}

#[test]
fn damaged_parameter_files_load_or_fail_cleanly_with_bounded_memory() {
    for (name, text) in [("sim.yaml", SIM_PARAMS), ("g1.yaml", G1_PARAMS)] {
        assert!(
            ParamsFile::parse(name, text).is_ok(),
            "{name} itself must load"
        );
        check_text_parser(
            &format!("params {name}"),
            text,
            |t| ParamsFile::parse("damaged.yaml", t).is_ok(),
            memory_bound_bytes,
        );
    }
}

#[test]
fn an_alias_bomb_is_refused_with_bounded_memory() {
    // Nine levels of nine aliases: 9^9 (387 million) strings if expanded.
    let mut text = String::from(
        "a: &a [\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\"]\n",
    );
    for level in b'b'..=b'i' {
        let prev = (level - 1) as char;
        let refs = vec![format!("*{prev}"); 9].join(",");
        text.push_str(&format!("{}: &{} [{refs}]\n", level as char, level as char));
    }
    text.push_str("node:\n  ros__parameters:\n    x: *i\n");
    let (ok, peak) = parse_metered(&text);
    assert!(!ok, "an alias bomb loaded");
    assert!(peak <= memory_bound_bytes(text.len()), "held {peak} bytes");
}
