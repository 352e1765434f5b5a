//! Added latency of the `point_tracker` node: image in to track out, over DDS.
//!
//! Runs itself in a private network namespace, starts the `point_tracker` executable next to
//! this one, publishes 640×480 rgb8 images at 30 Hz (a moving texture) with one active query, and
//! timestamps on arrival both the image (its own subscriber: the transport's latency) and the
//! node's track for it. Added latency = track arrival − image arrival; end-to-end = track
//! arrival − publish. Prints p50/p99/max and the ratio to the 5 ms goal.
//!
//! `cargo run --release -p point-tracker --bin point_tracker_bench [-- FRAMES]`

use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use futures::StreamExt;
use msgs::builtin_interfaces::msg::Time;
use msgs::geometry_msgs::msg::{Point, PointStamped};
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_msgs::msg::Header;
use node_runtime::{InitOptions, NetworkConfig, RosNode};
use opencv::core::{Mat, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;

const IN_NETNS: &str = "POINT_TRACKER_BENCH_IN_NETNS";
const DOMAIN: u16 = 77;
const GOAL_P99_MS: f64 = 5.0;

enum Arrival {
    Image(i64, Instant),
    Track(i64, Instant),
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let frames: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(600);
    if std::env::var_os(IN_NETNS).is_none() {
        let status = Command::new("unshare")
            .args(["-n", "sh", "-c", "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\""])
            .arg(std::env::current_exe()?)
            .arg(frames.to_string())
            .env(IN_NETNS, "1")
            .status()?;
        std::process::exit(status.code().unwrap_or(1));
    }
    let exe = std::env::current_exe()?.with_file_name("point_tracker");
    let mut child = Command::new(&exe)
        .args(["--ros-args", "-p", "history_length:=30"])
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| anyhow::anyhow!("{}: {e}", exe.display()))?;

    let mut me = RosNode::try_init_with(
        InitOptions {
            name: "point_tracker_bench".into(),
            namespace: "/".into(),
            args: vec![],
            network: NetworkConfig {
                domain_id: DOMAIN,
                localhost_only: true,
            },
            handle_signals: false,
            install_logger: false,
        },
        |_| {},
    )?;
    let sensor = node_runtime::qos::sensor(5);
    let images = me.create_publisher::<Image>("nav_camera/image_raw", sensor.clone())?;
    let queries =
        me.create_publisher::<PointStamped>("point_tracker/query", node_runtime::qos::reliable())?;
    let image_sub = me.create_subscription::<Image>("nav_camera/image_raw", sensor.clone())?;
    let track_sub = me.create_subscription::<TrackedPoint>("point_tracker/track", sensor)?;

    let (tx, rx) = mpsc::channel::<Arrival>();
    std::thread::spawn(move || {
        smol::block_on(async {
            let a = image_sub.async_stream();
            let b = track_sub.async_stream();
            futures::pin_mut!(a, b);
            loop {
                futures::select! {
                    m = a.select_next_some() => if let Ok((img, _)) = m {
                        let _ = tx.send(Arrival::Image(img.header.stamp.as_nanos(), Instant::now()));
                    },
                    m = b.select_next_some() => if let Ok((t, _)) = m {
                        let _ = tx.send(Arrival::Track(t.header.stamp.as_nanos(), Instant::now()));
                    },
                }
            }
        })
    });

    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(5);
    let texture = tracking::synth::texture(&mut rng, 900, 700)?;
    let make = |k: usize| -> anyhow::Result<Image> {
        let dx = 40.0 * (k as f64 * 0.05).sin();
        let m = Mat::from_slice_2d(&[[1.0, 0.0, dx - 100.0], [0.0, 1.0, -100.0]])?;
        let mut out = Mat::default();
        imgproc::warp_affine(
            &texture,
            &mut out,
            &m,
            Size::new(640, 480),
            imgproc::INTER_LINEAR,
            opencv::core::BORDER_REFLECT,
            Scalar::all(0.0),
        )?;
        Ok(Image {
            header: Header {
                stamp: Time::from_nanos(1_000_000_000 + k as i64 * 33_333_333),
                frame_id: "nav_camera_optical_frame".into(),
            },
            height: 480,
            width: 640,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 1920,
            data: out.data_bytes()?.to_vec(),
        })
    };
    // Pre-render so the publishing loop only publishes.
    let sequence: Vec<Image> = (0..120).map(make).collect::<anyhow::Result<_>>()?;

    // Warm-up: until the node answers a query (discovery both ways), at most 20 s.
    let start = Instant::now();
    let mut k = 0usize;
    let mut answered = false;
    while !answered {
        anyhow::ensure!(
            start.elapsed() < Duration::from_secs(20),
            "point_tracker did not answer within 20 s"
        );
        let mut img = sequence[k % sequence.len()].clone();
        img.header.stamp = Time::from_nanos(1_000_000_000 + k as i64 * 33_333_333);
        let stamp = img.header.stamp.clone();
        images.publish(img).map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if k % 10 == 5 {
            queries
                .publish(PointStamped {
                    header: Header {
                        stamp,
                        frame_id: String::new(),
                    },
                    point: Point {
                        x: 320.0,
                        y: 240.0,
                        z: 0.0,
                    },
                })
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
        std::thread::sleep(Duration::from_millis(33));
        while let Ok(a) = rx.try_recv() {
            answered |= matches!(a, Arrival::Track(..));
        }
        k += 1;
    }

    // Measurement.
    let mut published: HashMap<i64, Instant> = HashMap::new();
    let mut image_at: HashMap<i64, Instant> = HashMap::new();
    let mut track_at: HashMap<i64, Instant> = HashMap::new();
    let period = Duration::from_nanos(33_333_333);
    let mut next = Instant::now();
    for i in 0..frames {
        let mut img = sequence[(k + i) % sequence.len()].clone();
        let stamp = 1_000_000_000 + (k + i) as i64 * 33_333_333;
        img.header.stamp = Time::from_nanos(stamp);
        published.insert(stamp, Instant::now());
        images.publish(img).map_err(|e| anyhow::anyhow!("{e:?}"))?;
        next += period;
        while let Some(wait) = next.checked_duration_since(Instant::now()) {
            match rx.recv_timeout(wait) {
                Ok(Arrival::Image(s, t)) => {
                    image_at.insert(s, t);
                }
                Ok(Arrival::Track(s, t)) => {
                    track_at.insert(s, t);
                }
                Err(_) => break,
            }
        }
    }
    let settle = Instant::now() + Duration::from_millis(300);
    while let Some(wait) = settle.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(wait) {
            Ok(Arrival::Image(s, t)) => {
                image_at.insert(s, t);
            }
            Ok(Arrival::Track(s, t)) => {
                track_at.insert(s, t);
            }
            Err(_) => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();

    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mut added = Vec::new();
    let mut end_to_end = Vec::new();
    let mut transport = Vec::new();
    for (stamp, sent) in &published {
        if let Some(img) = image_at.get(stamp) {
            transport.push(ms(img.duration_since(*sent)));
            if let Some(tr) = track_at.get(stamp) {
                added.push(ms(tr.saturating_duration_since(*img)));
            }
        }
        if let Some(tr) = track_at.get(stamp) {
            end_to_end.push(ms(tr.duration_since(*sent)));
        }
    }
    for v in [&mut added, &mut end_to_end, &mut transport] {
        v.sort_by(f64::total_cmp);
    }
    anyhow::ensure!(!added.is_empty(), "no image and track pair arrived");
    let rmem = std::fs::read_to_string("/proc/sys/net/core/rmem_max").unwrap_or_default();
    println!(
        "point_tracker latency · backend lk · 640x480 rgb8 at 30 Hz · {frames} images published · net.core.rmem_max {}",
        rmem.trim()
    );
    println!(
        "received: images {}/{frames}, tracks {}/{frames}",
        image_at.len().min(frames),
        track_at.len().min(frames)
    );
    for (name, v) in [
        ("image transport (publish -> image in)", &transport),
        ("end to end (publish -> track out)", &end_to_end),
        ("added by the node (image in -> track out)", &added),
    ] {
        if v.is_empty() {
            continue;
        }
        println!(
            "{name:<44} p50 {:6.2} ms  p99 {:6.2} ms  max {:6.2} ms  (n={})",
            percentile(v, 0.5),
            percentile(v, 0.99),
            v[v.len() - 1],
            v.len()
        );
    }
    let p99 = percentile(&added, 0.99);
    println!(
        "added latency p99 {p99:.2} ms vs goal {GOAL_P99_MS} ms: ratio {:.2}",
        p99 / GOAL_P99_MS
    );
    Ok(())
}
