//! `teleop`: keyboard nudges of the head and hand targets in a terminal, published on
//! `teleop/targets` while engaged. Keys, topics and parameters: README.md.

use std::io::{IsTerminal, Write};

use crossterm::event::{self, Event};
use crossterm::{cursor, execute, terminal};
use futures::{FutureExt, StreamExt};
use msgs::geometry_msgs::msg::{Point, Pose, PoseStamped, Quaternion};
use msgs::head_msgs::msg::HandEyeTargets;
use msgs::std_msgs::msg::Header;
use nalgebra::{UnitQuaternion, Vector3};
use node_runtime::drops::{check_pose, check_pose_stamped};
use node_runtime::{qos, RosNode};
use teleop::{command, Command, Positions, Steps, HELP};

const NODE_NAME: &str = "teleop";
/// Without wbc/targets, the head_track target sits this far above head_link (both on the torso:
/// head_track at torso + 0.4 m, head_link at torso - 0.044 m, fact sheet §1.4) ...
const HEAD_TRACK_ABOVE_HEAD_LINK_M: f64 = 0.444;
/// ... and the hands at the deployment's reset pose relative to the head target (reset.py:
/// head (0, 0, 1.24), hands (0.22, ±0.15, 0.68) in the heading frame).
const HAND_FROM_HEAD_M: [f64; 3] = [0.22, 0.15, -0.56];

fn declare(d: &mut node_runtime::Declarations) {
    d.double("rate_hz", 30.0)
        .range(1.0, 500.0)
        .description("publish rate of teleop/targets while engaged (the original's 0.03 s)");
    d.double("step_m", 0.02)
        .range(1e-4, 0.5)
        .description("arrow and page keys: step of all three targets");
    d.double("hand_step_m", 0.01)
        .range(1e-4, 0.5)
        .description("letter keys: step of the hands");
    d.string("world_frame", "world")
        .description("frame of the targets");
}

fn main() {
    let mut node = RosNode::init(NODE_NAME, declare);
    let get = |n: &str| node.param::<f64>(n);
    let (rate_hz, steps, world_frame) = match (
        get("rate_hz"),
        get("step_m"),
        get("hand_step_m"),
        node.param::<String>("world_frame"),
    ) {
        (Ok(r), Ok(b), Ok(h), Ok(w)) if !w.is_empty() => (
            r,
            Steps {
                body_m: b,
                hand_m: h,
            },
            w,
        ),
        _ => {
            eprintln!("error: parameter 'world_frame': must not be empty");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    if !std::io::stdin().is_terminal() {
        eprintln!("error: teleop reads keys from an interactive terminal, and stdin is not a tty (run it in a terminal, not through a pipe or a launch file)");
        std::process::exit(node_runtime::node::EXIT_USAGE);
    }
    if let Err(e) = terminal::enable_raw_mode() {
        eprintln!("error: cannot put the terminal in raw mode: {e}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
    let result = run(&mut node, rate_hz, steps, &world_frame);
    let _ = terminal::disable_raw_mode();
    println!();
    if let Err(e) = result {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
}

fn position(p: &Pose) -> Vector3<f64> {
    Vector3::new(p.position.x, p.position.y, p.position.z)
}

fn with_position(mut p: Pose, v: &Vector3<f64>) -> Pose {
    p.position = Point {
        x: v.x,
        y: v.y,
        z: v.z,
    };
    p
}

/// Targets derived from the head pose alone: head_track above head_link, hands at the reset pose.
fn from_head_pose(head: &Pose) -> HandEyeTargets {
    let q = &head.orientation;
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    let (_, _, yaw) = r.euler_angles();
    let heading = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let head_track = position(head) + r * Vector3::new(0.0, 0.0, HEAD_TRACK_ABOVE_HEAD_LINK_M);
    let [x, y, z] = HAND_FROM_HEAD_M;
    let level = |v: &Vector3<f64>| {
        let hq = heading.quaternion();
        Pose {
            position: Point {
                x: v.x,
                y: v.y,
                z: v.z,
            },
            orientation: Quaternion {
                x: hq.i,
                y: hq.j,
                z: hq.k,
                w: hq.w,
            },
        }
    };
    HandEyeTargets {
        head: level(&head_track),
        left_hand: level(&(head_track + heading * Vector3::new(x, y, z))),
        right_hand: level(&(head_track + heading * Vector3::new(x, -y, z))),
        ..HandEyeTargets::default()
    }
}

fn screen(
    engaged: bool,
    base_from: &str,
    p: Option<&Positions>,
    note: &str,
) -> std::io::Result<()> {
    let mut out = std::io::stdout();
    execute!(
        out,
        cursor::MoveTo(0, 0),
        terminal::Clear(terminal::ClearType::All)
    )?;
    let mut lines = vec![
        "HEAD teleop: nudges the head and hand targets on teleop/targets (world frame)".to_string(),
        String::new(),
    ];
    for (keys, what) in HELP {
        lines.push(format!("  {keys:<18} {what}"));
    }
    lines.push(String::new());
    lines.push(format!(
        "state: {}   start pose from: {base_from}",
        if engaged {
            "ENGAGED (publishing, overrides every other source)"
        } else {
            "released (not publishing)"
        }
    ));
    if let Some(p) = p {
        let f = |v: &Vector3<f64>| format!("({:+.3}, {:+.3}, {:+.3})", v.x, v.y, v.z);
        lines.push(format!(
            "head {}  left {}  right {}",
            f(&p.head),
            f(&p.left_hand),
            f(&p.right_hand)
        ));
    }
    if !note.is_empty() {
        lines.push(note.to_string());
    }
    // Raw mode: lines need an explicit carriage return.
    write!(out, "{}\r\n", lines.join("\r\n"))?;
    out.flush()
}

fn run(node: &mut RosNode, rate_hz: f64, steps: Steps, world_frame: &str) -> anyhow::Result<()> {
    let publisher = node.create_publisher::<HandEyeTargets>("teleop/targets", qos::reliable())?;
    let (wbc, wbc_drops) =
        node.create_checked_subscription::<HandEyeTargets>("wbc/targets", qos::reliable())?;
    let (heads, head_drops) = node.create_checked_subscription::<PoseStamped>(
        "localization/head_pose",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    // Keys come from a blocking reader thread; it ends with the process.
    let (key_tx, key_rx) = smol::channel::unbounded();
    std::thread::spawn(move || loop {
        match event::read() {
            Ok(Event::Key(k)) => {
                if key_tx.send_blocking(k).is_err() {
                    break;
                }
            }
            Ok(_) => {}
            Err(_) => break,
        }
    });
    let clock = node.clock().clone();
    let mut rate = node.rate(rate_hz);
    let mut latest_wbc: Option<HandEyeTargets> = None;
    let mut latest_head: Option<Pose> = None;
    // The targets being published, and the ones they started from (for reset).
    let mut current: Option<(HandEyeTargets, HandEyeTargets)> = None;
    let mut engaged = false;
    let mut base_from = "nothing yet (waiting for wbc/targets or localization/head_pose)";
    screen(engaged, base_from, None, "")?;
    node.run(async {
        let wbc = wbc.async_stream();
        let heads = heads.async_stream();
        futures::pin_mut!(wbc, heads);
        loop {
            let tick = rate.sleep().fuse();
            futures::pin_mut!(tick);
            futures::select! {
                r = wbc.select_next_some() => if let Ok((m, _)) = r {
                    match check_pose("head", &m.head).and(check_pose("left_hand", &m.left_hand)).and(check_pose("right_hand", &m.right_hand)) {
                        Ok(()) => { wbc_drops.accept(); latest_wbc = Some(m); }
                        Err(why) => wbc_drops.drop_message(&why),
                    }
                },
                r = heads.select_next_some() => if let Ok((m, _)) = r {
                    match check_pose_stamped(&m) {
                        Ok(()) => { head_drops.accept(); latest_head = Some(m.pose); }
                        Err(why) => head_drops.drop_message(&why),
                    }
                },
                k = key_rx.recv().fuse() => {
                    let Ok(key) = k else { return Ok(()) };
                    let mut note = String::new();
                    match command(&key, steps) {
                        None => {}
                        Some(Command::Quit) => return Ok(()),
                        Some(Command::ToggleEngaged) => {
                            if engaged {
                                engaged = false;
                            } else {
                                let base = match (&latest_wbc, &latest_head) {
                                    (Some(w), _) => { base_from = "wbc/targets"; Some(w.clone()) }
                                    (None, Some(h)) => { base_from = "localization/head_pose (hands at the reset pose)"; Some(from_head_pose(h)) }
                                    (None, None) => None,
                                };
                                match base {
                                    Some(b) => { current = Some((b.clone(), b)); engaged = true; }
                                    None => note = "cannot engage: no wbc/targets and no localization/head_pose received yet".into(),
                                }
                            }
                        }
                        Some(Command::Reset) => {
                            if let Some((t, start)) = current.as_mut() {
                                *t = start.clone();
                            }
                        }
                        Some(Command::Nudge { head, left_hand, right_hand }) => {
                            if let (true, Some((t, _))) = (engaged, current.as_mut()) {
                                let p = Positions { head: position(&t.head), left_hand: position(&t.left_hand), right_hand: position(&t.right_hand) }
                                    .nudged(&head, &left_hand, &right_hand);
                                t.head = with_position(t.head.clone(), &p.head);
                                t.left_hand = with_position(t.left_hand.clone(), &p.left_hand);
                                t.right_hand = with_position(t.right_hand.clone(), &p.right_hand);
                            } else {
                                note = "released: press Enter or t to engage first".into();
                            }
                        }
                    }
                    let shown = current.as_ref().map(|(t, _)| Positions { head: position(&t.head), left_hand: position(&t.left_hand), right_hand: position(&t.right_hand) });
                    screen(engaged, base_from, shown.as_ref(), &note)?;
                },
                ok = tick => {
                    if !ok {
                        return Ok(());
                    }
                    if let (true, Some((t, _))) = (engaged, current.as_ref()) {
                        let mut m = t.clone();
                        m.header = Header { stamp: clock.now(), frame_id: world_frame.to_string() };
                        m.source = HandEyeTargets::SOURCE_TELEOP;
                        if let Err(e) = publisher.publish(m) {
                            log::warn!("publishing teleop/targets failed: {e:?}");
                        }
                    }
                },
            }
        }
    })
}
