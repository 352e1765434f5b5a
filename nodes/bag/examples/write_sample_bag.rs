//! Writes a small bag with one topic of each kind the project records, and prints (as JSON on stdout)
//! every message written: topic, type, log time, payload (hex) and the field values a reader must
//! decode. `tests/bag/test_library.py` reads the bag with rosbags and mcap-ros2-support and compares.
//!
//! usage: write_sample_bag DIR [zstd]

use msgs::RosMessage;
use serde_json::json;

use bag::qos::{QosProfile, ReliabilityKind};
use bag::writer::{BagWriter, Compression, TopicSpec, WriterOptions};

const MESSAGES_PER_TOPIC: u64 = 5;
const START_NS: u64 = 1_700_000_000_000_000_000;
const PERIOD_NS: u64 = 33_000_000;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .ok_or_else(|| anyhow::anyhow!("usage: write_sample_bag DIR [zstd]"))?;
    let compression = match args.next().as_deref() {
        Some("zstd") => Compression::Zstd,
        _ => Compression::None,
    };
    // Small chunks, so the sample has several of them (and a truncation test has something to keep).
    let options = WriterOptions {
        compression,
        chunk_size_bytes: 2048,
        ..WriterOptions::default()
    };
    let mut w = BagWriter::create(std::path::Path::new(&dir), options)?;
    let best_effort = QosProfile {
        reliability: ReliabilityKind::BestEffort,
        ..QosProfile::default()
    };
    let t_string = w.add_topic(TopicSpec::new(
        "/chatter",
        "std_msgs/msg/String",
        vec![QosProfile::default()],
        "",
    ));
    let t_image = w.add_topic(TopicSpec::new(
        "/nav_camera/image_raw",
        "sensor_msgs/msg/Image",
        vec![best_effort.clone()],
        "",
    ));
    let t_low = w.add_topic(TopicSpec::new(
        "/lowstate",
        "unitree_hg/msg/LowState",
        vec![best_effort],
        "",
    ));
    let t_targets = w.add_topic(TopicSpec::new(
        "/wbc/targets",
        "head_msgs/msg/HandEyeTargets",
        vec![QosProfile::default()],
        "",
    ));
    let mut out = Vec::new();
    for i in 0..MESSAGES_PER_TOPIC {
        let t = START_NS + i * PERIOD_NS;
        let stamp = msgs::builtin_interfaces::msg::Time::from_nanos(t as i64);

        let s = msgs::std_msgs::msg::String {
            data: format!("hello {i}"),
        };
        let bytes = msgs::cdr::to_bytes(&s)?;
        w.write(t_string, t, t, &bytes)?;
        out.push(json!({"topic": "/chatter", "type": msgs::std_msgs::msg::String::TYPE_NAME, "log_time": t, "hex": hex(&bytes), "fields": {"data": s.data}}));

        let mut img = msgs::sensor_msgs::msg::Image::default();
        img.header.stamp = stamp.clone();
        img.header.frame_id = "nav_camera_optical_frame".into();
        img.width = 4;
        img.height = 3;
        img.encoding = "rgb8".into();
        img.step = 12;
        img.data = (0..36u8).map(|b| b.wrapping_add(i as u8)).collect();
        let bytes = msgs::cdr::to_bytes(&img)?;
        w.write(t_image, t + 1, t, &bytes)?;
        out.push(json!({"topic": "/nav_camera/image_raw", "type": msgs::sensor_msgs::msg::Image::TYPE_NAME, "log_time": t + 1, "hex": hex(&bytes),
            "fields": {"width": 4, "height": 3, "encoding": "rgb8", "data": img.data, "header.frame_id": "nav_camera_optical_frame"}}));

        let mut low = msgs::unitree_hg::msg::LowState {
            tick: 1000 + i as u32,
            ..Default::default()
        };
        low.motor_state[3].q = 0.25 * i as f32;
        low.seal();
        let bytes = msgs::cdr::to_bytes(&low)?;
        w.write(t_low, t + 2, t, &bytes)?;
        out.push(json!({"topic": "/lowstate", "type": msgs::unitree_hg::msg::LowState::TYPE_NAME, "log_time": t + 2, "hex": hex(&bytes),
            "fields": {"tick": low.tick, "crc": low.crc, "motor_state.3.q": low.motor_state[3].q}}));

        let mut targets = msgs::head_msgs::msg::HandEyeTargets::default();
        targets.header.stamp = stamp;
        targets.header.frame_id = "world".into();
        targets.head.position.x = 1.5 + i as f64;
        targets.source = msgs::head_msgs::msg::HandEyeTargets::SOURCE_REACHING;
        let bytes = msgs::cdr::to_bytes(&targets)?;
        w.write(t_targets, t + 3, t, &bytes)?;
        out.push(json!({"topic": "/wbc/targets", "type": msgs::head_msgs::msg::HandEyeTargets::TYPE_NAME, "log_time": t + 3, "hex": hex(&bytes),
            "fields": {"source": targets.source, "head.position.x": targets.head.position.x, "header.frame_id": "world"}}));
    }
    w.finish()?;
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}
