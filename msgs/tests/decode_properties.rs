//! Property tests of every message decoder (issue #19): whatever bytes arrive — random ones, or a valid
//! encoding with bytes flipped, a length prefix inflated or the tail cut — `cdr::from_bytes` returns a
//! value or an error, never panics, and never holds more memory than a bounded multiple of the input.
//!
//! Seeded and deterministic (`hostile-input`): `HEAD_PROPERTY_CASES` cases for each type (default 100 000 in
//! a release build) and `HEAD_PROPERTY_SEED`.

use hostile_input::{cases, damaged, metered, runner, MeteredAllocator};
use msgs::{cdr, RosMessage, TypeVisitor, ALL_TYPE_NAMES};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

#[global_allocator]
static ALLOCATOR: MeteredAllocator = MeteredAllocator;

/// CDR's sequence and string length prefixes are 4 bytes.
const CDR_LENGTH_BYTES: usize = 4;

/// The most a decode of `n` input bytes may hold at once: serde preallocates a sequence from its length
/// prefix, capped at 1 MiB per sequence (its "cautious" size hint); each nested sequence needs at least its
/// 4-byte prefix in the input.
fn memory_bound_bytes(n: usize) -> usize {
    64 * n + (n / 4 + 1) * (1 << 20)
}

/// Inputs for one type: random bytes behind a valid header, or a valid encoding of `seed` damaged.
fn inputs(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let random = proptest::collection::vec(any::<u8>(), 0..256).prop_map(|body| {
        let mut b = cdr::CDR_LE_HEADER.to_vec();
        b.extend(body);
        b
    });
    prop_oneof![1 => random, 3 => damaged(seed, CDR_LENGTH_BYTES)]
}

/// A valid encoding to damage: the type's default value.
fn seed_encoding<T: RosMessage>() -> Vec<u8> {
    cdr::to_bytes(&T::default()).expect("a default value encodes")
}

/// Runs `cases` inputs through one type's decoder.
struct CheckDecoder {
    cases: u32,
}

impl TypeVisitor for CheckDecoder {
    type Output = Result<(), String>;
    fn visit<T: RosMessage>(self) -> Self::Output {
        let seed = seed_encoding::<T>();
        let mut runner = runner(T::TYPE_NAME, self.cases);
        runner
            .run(&inputs(seed), |bytes| {
                let (decoded, peak) = metered(|| cdr::from_bytes::<T>(&bytes));
                let bound = memory_bound_bytes(bytes.len());
                if peak > bound {
                    return Err(TestCaseError::fail(format!(
                        "decoding {} bytes held {peak} bytes (bound {bound}); ok: {}",
                        bytes.len(),
                        decoded.is_ok()
                    )));
                }
                // A value that decodes encodes again (what a node forwards or records).
                if let Ok(v) = decoded {
                    cdr::to_bytes(&v)
                        .map_err(|e| TestCaseError::fail(format!("re-encoding: {e}")))?;
                }
                Ok(())
            })
            .map_err(|e| format!("{}: {e}", T::TYPE_NAME))
    }
}

/// What the nodes take from the network or a bag (a test of their own, so a failure names them first).
const WIRE_TYPES: &[&str] = &[
    "unitree_hg/msg/LowState",
    "unitree_hg/msg/LowCmd",
    "head_msgs/msg/JointCommand",
    "head_msgs/msg/HandEyeTargets",
    "head_msgs/msg/TrackedPoint",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/Imu",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PointStamped",
    "std_msgs/msg/Bool",
    "rosgraph_msgs/msg/Clock",
];

#[test]
fn every_message_type_decodes_damaged_and_random_bytes_without_panic_or_unbounded_memory() {
    let mut failures = Vec::new();
    for name in ALL_TYPE_NAMES.iter().filter(|n| !WIRE_TYPES.contains(n)) {
        if let Some(Err(e)) = msgs::visit_type(name, CheckDecoder { cases: cases() }) {
            failures.push(e);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn what_the_nodes_subscribe_decodes_any_bytes_without_panic_or_unbounded_memory() {
    let mut failures = Vec::new();
    for name in WIRE_TYPES {
        match msgs::visit_type(name, CheckDecoder { cases: cases() }) {
            Some(Err(e)) => failures.push(e),
            None => failures.push(format!("{name}: no such type")),
            Some(Ok(())) => {}
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_damaged_lowstate_or_lowcmd_that_decodes_to_another_message_fails_its_crc() {
    use msgs::unitree_hg::msg::{LowCmd, LowState};
    let mut state = LowState {
        tick: 1234,
        ..LowState::default()
    };
    state.motor_state[3].q = 0.5;
    state.seal();
    let mut cmd = LowCmd::default();
    cmd.motor_cmd[3].q = 0.5;
    cmd.motor_cmd[3].kp = 40.0;
    cmd.seal();
    // Decoded, different from the original, and its CRC valid: the bridge (or the robot) would act on it.
    let (state_bytes, cmd_bytes) = (cdr::to_bytes(&state).unwrap(), cdr::to_bytes(&cmd).unwrap());
    let state_check = move |bytes: &[u8]| {
        cdr::from_bytes::<LowState>(bytes).is_ok_and(|m| m != state && m.crc_is_valid())
    };
    let cmd_check = move |bytes: &[u8]| {
        cdr::from_bytes::<LowCmd>(bytes).is_ok_and(|m| m != cmd && m.crc_is_valid())
    };
    type SlippedThrough = Box<dyn Fn(&[u8]) -> bool>;
    let targets: [(&str, Vec<u8>, SlippedThrough); 2] = [
        ("LowState", state_bytes, Box::new(state_check)),
        ("LowCmd", cmd_bytes, Box::new(cmd_check)),
    ];
    for (name, seed, slipped_through) in targets {
        let mut runner = runner(&format!("{name} crc"), cases());
        runner
            .run(&damaged(seed, CDR_LENGTH_BYTES), |bytes| {
                prop_assert!(!slipped_through(&bytes), "a changed {name} passed its CRC");
                Ok(())
            })
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn the_meter_sees_what_a_decode_holds() {
    // A string whose prefix announces 1 MiB with the bytes present: the decode holds at least that.
    let mut bytes = cdr::CDR_LE_HEADER.to_vec();
    bytes.extend_from_slice(&(1u32 << 20).to_le_bytes());
    bytes.extend(std::iter::repeat_n(b'a', (1 << 20) - 1));
    bytes.push(0);
    let (decoded, peak) = metered(|| cdr::from_bytes::<msgs::std_msgs::msg::String>(&bytes));
    assert_eq!(decoded.unwrap().data.len(), (1 << 20) - 1);
    assert!(peak >= (1 << 20) - 1, "peak {peak}");
}
