//! Publishes the recording load of the bag benchmark and tests: 640×480 rgb8 images at 30 Hz
//! (`/nav_camera/image_raw`, best effort), unitree_hg LowState at 500 Hz (`/lowstate`, best effort) and
//! head_msgs HandEyeTargets at 30 Hz (`/wbc/targets`, reliable), each message different. It waits until
//! every writer has a matched reader, publishes for `--duration-s`, then writes a JSON report with, per
//! topic, the type, the number sent and the CRC-32 and length of every payload (CDR with its 4-byte
//! header, exactly as a recorder stores it), so a test can compare a bag message by message.
//!
//! usage: bag_load_publisher --duration-s S --report FILE [--image-hz 30] [--lowstate-hz 500] [--targets-hz 30]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use msgs::RosMessage;
use rustdds::no_key::DataWriter;
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{QosPolicyBuilder, RTPSEntity};

use bag::raw::{RawMessage, RawSerializer};

const IMAGE_WIDTH: u32 = 640;
const IMAGE_HEIGHT: u32 = 480;
const RGB8_BYTES_PER_PIXEL: u32 = 3;
const MATCH_TIMEOUT: Duration = Duration::from_secs(20);
/// Time between seeing every reader and the first message.
const MATCH_SETTLE: Duration = Duration::from_millis(1500);
/// How long a writer stays after its last sample (see `stream`).
const LINGER: Duration = Duration::from_millis(300);
/// Keep-last depth of the publisher's writers (see the best-effort QoS below).
const PUBLISHER_DEPTH: i32 = 100;

struct Args {
    duration_s: f64,
    report: String,
    image_hz: f64,
    lowstate_hz: f64,
    targets_hz: f64,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        duration_s: 10.0,
        report: String::new(),
        image_hz: 30.0,
        lowstate_hz: 500.0,
        targets_hz: 30.0,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let v = it.next().with_context(|| format!("{k} needs a value"))?;
        match k.as_str() {
            "--duration-s" => a.duration_s = v.parse()?,
            "--report" => a.report = v,
            "--image-hz" => a.image_hz = v.parse()?,
            "--lowstate-hz" => a.lowstate_hz = v.parse()?,
            "--targets-hz" => a.targets_hz = v.parse()?,
            other => bail!("unknown argument {other}"),
        }
    }
    if a.report.is_empty() {
        bail!("--report FILE is required");
    }
    Ok(a)
}

fn now_stamp() -> msgs::builtin_interfaces::msg::Time {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos();
    msgs::builtin_interfaces::msg::Time::from_nanos(ns as i64)
}

#[derive(Default, serde::Serialize)]
struct TopicReport {
    #[serde(rename = "type")]
    type_name: String,
    sent: u64,
    crc32: Vec<u32>,
    len: Vec<usize>,
}

fn stream<F>(
    writer: DataWriter<RawMessage, RawSerializer>,
    hz: f64,
    duration: Duration,
    type_name: &str,
    mut make: F,
) -> Result<TopicReport>
where
    F: FnMut(u64) -> Result<Vec<u8>>,
{
    let mut report = TopicReport {
        type_name: type_name.to_string(),
        ..Default::default()
    };
    if hz <= 0.0 {
        return Ok(report);
    }
    let period = Duration::from_secs_f64(1.0 / hz);
    let start = Instant::now();
    let mut i = 0u64;
    while start.elapsed() < duration {
        let due = start + period * i as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let bytes = make(i)?;
        report.crc32.push(crc32fast::hash(&bytes));
        report.len.push(bytes.len());
        writer
            .write(RawMessage(bytes.into()), None)
            .map_err(|e| anyhow::anyhow!("write failed: {e:?}"))?;
        report.sent += 1;
        i += 1;
    }
    // A reliable writer keeps what was not acknowledged yet; give the reader the time to fetch it.
    let _ = writer.wait_for_acknowledgments(Duration::from_secs(2));
    // RustDDS sends from its event-loop thread: a best-effort sample written just before the writer is
    // dropped may never leave the process. Linger so the last samples are on the wire.
    std::thread::sleep(LINGER);
    Ok(report)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let context = node_runtime::context_from_env()?;
    let participant = context.domain_participant();
    let publisher = participant.create_publisher(&QosPolicyBuilder::new().build())?;
    let best_effort = QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        // Deeper than the "keep last few" of DESIGN.md on purpose: a RustDDS writer hands samples to its
        // event-loop thread through its history, and a best-effort sample that is pushed out of a short
        // history while that thread is busy (sending an image, or descheduled on a loaded machine) is
        // never sent. That would be a loss at the publisher, which this load must not confuse with the
        // recorder's (both show as sequence-number gaps at the recorder).
        .history(History::KeepLast {
            depth: PUBLISHER_DEPTH,
        })
        .build();
    let reliable = QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(100),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: PUBLISHER_DEPTH,
        })
        .build();
    let make_writer = |topic: &str,
                       dds_type: String,
                       qos: &rustdds::QosPolicies|
     -> Result<DataWriter<RawMessage, RawSerializer>> {
        let t = participant.create_topic(
            format!("rt/{topic}"),
            dds_type,
            qos,
            rustdds::TopicKind::NoKey,
        )?;
        Ok(publisher
            .create_datawriter_no_key::<RawMessage, RawSerializer>(&t, Some(qos.clone()))?)
    };
    type Image = msgs::sensor_msgs::msg::Image;
    type LowState = msgs::unitree_hg::msg::LowState;
    type Targets = msgs::head_msgs::msg::HandEyeTargets;
    let w_image = make_writer("nav_camera/image_raw", Image::dds_type_name(), &best_effort)?;
    let w_low = make_writer("lowstate", LowState::dds_type_name(), &best_effort)?;
    let w_targets = make_writer("wbc/targets", Targets::dds_type_name(), &reliable)?;

    let waited = Instant::now();
    // Wait until discovery shows a reader on every topic (RustDDS writers do not expose their matches).
    let topics = ["rt/nav_camera/image_raw", "rt/lowstate", "rt/wbc/targets"];
    let own = participant.guid().prefix;
    while !topics.iter().all(|t| {
        participant.discovered_readers().iter().any(|r| {
            r.subscription_topic_data.topic_name() == *t
                && r.reader_proxy.remote_reader_guid.prefix != own
        })
    }) {
        if waited.elapsed() > MATCH_TIMEOUT {
            bail!("no subscriber matched every topic within {MATCH_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Matching is seen here before the reader side has matched us (on a loaded machine, by hundreds of
    // milliseconds); a best-effort sample sent in between is lost before the recorder can see it.
    std::thread::sleep(MATCH_SETTLE);
    eprintln!(
        "bag_load_publisher: subscribers matched, publishing for {} s",
        args.duration_s
    );

    let duration = Duration::from_secs_f64(args.duration_s);
    let failed = Arc::new(AtomicBool::new(false));
    let (image_hz, low_hz, targets_hz) = (args.image_hz, args.lowstate_hz, args.targets_hz);
    let images = std::thread::spawn(move || {
        let mut img = Image {
            width: IMAGE_WIDTH,
            height: IMAGE_HEIGHT,
            encoding: "rgb8".into(),
            step: IMAGE_WIDTH * RGB8_BYTES_PER_PIXEL,
            data: vec![0u8; (IMAGE_WIDTH * IMAGE_HEIGHT * RGB8_BYTES_PER_PIXEL) as usize],
            ..Default::default()
        };
        img.header.frame_id = "nav_camera_optical_frame".into();
        stream(w_image, image_hz, duration, Image::TYPE_NAME, |i| {
            img.header.stamp = now_stamp();
            // Different content in every frame (a moving gradient), cheap to make.
            for (k, px) in img.data.iter_mut().enumerate().step_by(97) {
                *px = (k as u64 + i) as u8;
            }
            img.data[0] = i as u8;
            Ok(msgs::cdr::to_bytes(&img)?)
        })
    });
    let lows = std::thread::spawn(move || {
        let mut low = LowState::default();
        stream(w_low, low_hz, duration, LowState::TYPE_NAME, |i| {
            low.tick = i as u32;
            low.motor_state[(i % 35) as usize].q = i as f32 * 1e-3;
            low.seal();
            Ok(msgs::cdr::to_bytes(&low)?)
        })
    });
    let targets = std::thread::spawn(move || {
        let mut t = Targets::default();
        t.header.frame_id = "world".into();
        stream(w_targets, targets_hz, duration, Targets::TYPE_NAME, |i| {
            t.header.stamp = now_stamp();
            t.head.position.x = i as f64 * 0.01;
            Ok(msgs::cdr::to_bytes(&t)?)
        })
    });
    let mut report = std::collections::BTreeMap::new();
    for (name, h) in [
        ("/nav_camera/image_raw", images),
        ("/lowstate", lows),
        ("/wbc/targets", targets),
    ] {
        match h.join() {
            Ok(Ok(r)) => {
                report.insert(name.to_string(), r);
            }
            Ok(Err(e)) => {
                failed.store(true, Ordering::Relaxed);
                eprintln!("bag_load_publisher: {name}: {e:#}");
            }
            Err(_) => failed.store(true, Ordering::Relaxed),
        }
    }
    std::fs::write(&args.report, serde_json::to_string(&report)?)?;
    for (name, r) in &report {
        eprintln!("bag_load_publisher: {name}: sent {}", r.sent);
    }
    if failed.load(Ordering::Relaxed) {
        bail!("a stream failed");
    }
    Ok(())
}
