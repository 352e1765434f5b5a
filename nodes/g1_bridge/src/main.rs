//! `g1_bridge`: `joint_command` → `rt/lowcmd`, `rt/lowstate` → `joint_states`, `imu`, `tf`, through the
//! safety chain. Topics, parameters and behaviour: README.md.

use anyhow::Context as _;
use futures::{FutureExt, StreamExt};
use g1_bridge::safety::{
    BridgeState, MotorLimits, SafetyChain, SafetyConfig, SafetyEvent, Transition, WriterId,
};
use kinematics::{Data, JointKind, Model, G1_MOTOR_JOINT_NAMES};
use msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use msgs::geometry_msgs::msg::{PoseStamped, Transform, TransformStamped};
use msgs::head_msgs::msg::JointCommand;
use msgs::sensor_msgs::msg::{Imu, JointState};
use msgs::std_msgs::msg::{Bool, Header, String as StringMsg};
use msgs::std_srvs::srv::{SetBoolRequest, SetBoolResponse};
use msgs::tf2_msgs::msg::TFMessage;
use msgs::unitree::Remote;
use msgs::unitree_hg::msg::{LowCmd, LowState};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use node_runtime::ros2_client::dds::rustdds::RTPSEntity;
use node_runtime::ros2_client::{Name, Subscription};
use node_runtime::Publisher;
use node_runtime::{
    drops, qos, topic_type, Declarations, DropReason, Invalid, RosNode, Throttle, Wire,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const NODE_NAME: &str = "g1_bridge";
/// The URDF of this repository, used when `urdf_path` is empty.
const DEFAULT_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");
/// Depth of the LowState reader queue (the robot publishes at 500 Hz).
const LOWSTATE_QUEUE: usize = 10;
/// The trigger topics of the bridge's answers in lockstep (the simulator's names for them): each
/// LowState (joint_states and imu are out) and each joint_command (the LowCmd with it is out).
const LOCKSTEP_LOWSTATE_TOPIC: &str = "lowstate";
const LOCKSTEP_COMMAND_TOPIC: &str = "joint_command";
/// In lockstep every LowCmd is numbered: `reserve[0]`, `reserve[1]` the bridge's sim time (s, ns)
/// and `reserve[2]` its index among the LowCmds sent at that time (0, 1, ...), and the bridge notes
/// each as published on this topic at that time, so the simulator steps only once it has read every
/// one (the acknowledgements and the LowCmds may arrive in either order: a command landing a step late
/// in one run and not in another made two runs differ). Never set on the robot, where lockstep is
/// off: `reserve` stays zero.
const LOCKSTEP_LOWCMD_TOPIC: &str = "lowcmd";
/// LowCmds sent when the bridge stops, so damping lands even if one is lost.
const SHUTDOWN_DAMPING_REPEATS: usize = 5;
const SHUTDOWN_DAMPING_SPACING: Duration = Duration::from_millis(5);
/// Test only: panic in the main loop once ACTIVE for this many seconds (the panic path of
/// tests/bridge). Unset in any deployment.
const TEST_PANIC_ENV: &str = "G1_BRIDGE_TEST_PANIC_WHEN_ACTIVE_S";

/// Set by the panic hook when any thread of the process panics: the loop then damps and stops.
static PANICKED: AtomicBool = AtomicBool::new(false);
static PANIC_MESSAGE: Mutex<Option<String>> = Mutex::new(None);

/// Chains a hook before the default one that records the panic (thread and message), so that a panic
/// anywhere in the process, not only in the loop (which `catch_unwind` covers), leaves the robot damped.
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".into());
        let thread = std::thread::current()
            .name()
            .unwrap_or("unnamed")
            .to_string();
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut m) = PANIC_MESSAGE.try_lock() {
            m.get_or_insert(format!("thread '{thread}' panicked{at}: {payload}"));
        }
        PANICKED.store(true, Ordering::SeqCst);
        default(info);
    }));
}

fn panic_message() -> String {
    PANIC_MESSAGE
        .try_lock()
        .ok()
        .and_then(|m| m.clone())
        .unwrap_or_else(|| "a thread panicked".into())
}

fn declare(p: &mut Declarations) {
    p.string("urdf_path", "")
        .description("robot description (empty: urdf/g1_29dof.urdf of this repository)");
    p.double("ramp_s", 2.0)
        .range(0.1, 30.0)
        .description("time from the measured pose to the first commanded pose after arming");
    p.double("command_timeout_s", 0.1)
        .range(0.01, 5.0)
        .description("no joint_command this long while RAMP/ACTIVE: DAMPING");
    p.double("lowstate_timeout_s", 0.1)
        .range(0.01, 5.0)
        .description("no valid rt/lowstate this long while RAMP/ACTIVE: DAMPING");
    p.double("estop_heartbeat_timeout_s", 0.0)
        .range(0.0, 60.0)
        .description("while RAMP/ACTIVE, no estop message (true or false) this long: DAMPING; arming needs one this recent (0: off, the estop is latched)");
    p.double("arm_command_max_age_s", 0.5)
        .range(0.01, 10.0)
        .description("arming needs a joint_command at most this old");
    p.double("damping_kd", 8.0)
        .range(0.0, 30.0)
        .description("damping gain in DAMPING (N m s/rad)");
    p.double("kp_max", 200.0)
        .range(0.0, 1000.0)
        .description("largest stiffness passed to a motor (N m/rad)");
    p.double("kd_max", 15.0)
        .range(0.0, 100.0)
        .description("largest damping passed to a motor (N m s/rad)");
    p.double("velocity_limit_scale", 1.0)
        .range(0.05, 1.0)
        .description("fraction of the URDF joint speed limits used by the speed clamp");
    p.double("publish_rate_hz", 200.0)
        .range(10.0, 1000.0)
        .description("LowCmd stream rate (also sent on every joint_command)");
    p.double("state_publish_rate_hz", 100.0)
        .range(1.0, 1000.0)
        .description("rate of joint_states, imu and tf");
    p.double("not_following_error_rad", 0.25)
        .range(0.01, 3.0)
        .description("joint error counted as not following");
    p.double("not_following_s", 1.0)
        .range(0.1, 10.0)
        .description("how long most stiff joints must be off before it is reported");
    p.bool("damping_on_remote_select", true)
        .description("the remote's select button forces DAMPING, as on the original deployment");
    p.int("robot_domain_id", -1)
        .range(-1.0, 232.0)
        .description("DDS domain of the robot (-1: the ROS graph's own participant)");
    p.string("network_interface", "").description(
        "interface the robot is on, e.g. enp8s0 (empty: all; needs robot_domain_id >= 0)",
    );
    p.string("lowcmd_topic", "/lowcmd")
        .description("ROS name of rt/lowcmd");
    p.string("lowstate_topic", "/lowstate")
        .description("ROS name of rt/lowstate");
    p.string("imu_frame", "imu_in_pelvis")
        .description("frame_id of imu");
    p.bool("publish_world_tf", true)
        .description("publish world -> pelvis from localization/head_pose");
}

struct Params {
    urdf_path: String,
    publish_rate_hz: f64,
    state_publish_rate_hz: f64,
    robot_domain_id: i64,
    network_interface: String,
    lowcmd_topic: String,
    lowstate_topic: String,
    imu_frame: String,
    publish_world_tf: bool,
}

fn safety_config(node: &RosNode, model: &Model) -> anyhow::Result<SafetyConfig> {
    let kp_max: f64 = node.param("kp_max")?;
    let kd_max: f64 = node.param("kd_max")?;
    let scale: f64 = node.param("velocity_limit_scale")?;
    let mut limits = Vec::new();
    for name in G1_MOTOR_JOINT_NAMES {
        let j = model
            .joint_index(name)
            .map(|i| &model.joints()[i])
            .with_context(|| format!("the URDF has no joint {name}"))?;
        let l = j
            .limits
            .with_context(|| format!("the URDF gives joint {name} no limits"))?;
        limits.push(MotorLimits {
            lower_rad: l.lower,
            upper_rad: l.upper,
            velocity_rad_s: l.velocity * scale,
            effort_nm: l.effort,
            kp_max,
            kd_max,
        });
    }
    let config = SafetyConfig {
        joint_names: G1_MOTOR_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        limits,
        ramp_s: node.param("ramp_s")?,
        command_timeout_s: node.param("command_timeout_s")?,
        lowstate_timeout_s: node.param("lowstate_timeout_s")?,
        damping_kd: node.param("damping_kd")?,
        arm_command_max_age_s: node.param("arm_command_max_age_s")?,
        not_following_error_rad: node.param("not_following_error_rad")?,
        not_following_s: node.param("not_following_s")?,
        damping_buttons: if node.param::<bool>("damping_on_remote_select")? {
            Remote::BUTTON_SELECT
        } else {
            0
        },
        estop_heartbeat_timeout_s: node.param("estop_heartbeat_timeout_s")?,
    };
    // Limits from the URDF or parameters that the clamps cannot use stop the node here, in one line.
    config.validate()?;
    Ok(config)
}

fn transform(
    parent: &str,
    child: &str,
    pose: &Isometry3<f64>,
    stamp: &msgs::builtin_interfaces::msg::Time,
) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp: stamp.clone(),
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform::from_isometry(pose),
    }
}

/// Parent → child transforms of every joint of the URDF at configuration `q` (motor order).
fn joint_transforms(
    model: &Model,
    q: &[f64],
    moving: bool,
    stamp: &msgs::builtin_interfaces::msg::Time,
) -> Vec<TransformStamped> {
    let mut out = Vec::new();
    for j in model.joints() {
        let local = match (j.kind, j.dof) {
            (JointKind::Revolute | JointKind::Continuous, Some(d)) if moving => {
                j.origin * UnitQuaternion::from_axis_angle(&j.axis, q[d])
            }
            (JointKind::Prismatic, Some(d)) if moving => {
                j.origin * Translation3::from(j.axis.into_inner() * q[d])
            }
            (_, None) if !moving => j.origin,
            _ => continue,
        };
        out.push(transform(
            &model.links()[j.parent_link].name,
            &model.links()[j.child_link].name,
            &local,
            stamp,
        ));
    }
    out
}

struct Outputs {
    lowcmd: Publisher<LowCmd>,
    state: Publisher<StringMsg>,
    joint_states: Publisher<JointState>,
    imu: Publisher<Imu>,
    tf: Publisher<TFMessage>,
    diagnostics: Publisher<DiagnosticArray>,
}

impl Outputs {
    fn send(&self, cmd: LowCmd, throttle: &Throttle) {
        if let Err(e) = self.lowcmd.publish(cmd) {
            throttle.log(
                log::Level::Warn,
                "lowcmd",
                format_args!("LowCmd not sent: {e:?}"),
            );
        }
    }

    fn report(&self, t: &Transition, detail: Option<&str>) {
        let text = match detail {
            Some(d) => format!("{}: {d}", t.to.as_str()),
            None => t.to.as_str().to_string(),
        };
        match t.to {
            BridgeState::Damping => {
                log::warn!("{} -> {}: {}", t.from.as_str(), t.to.as_str(), t.reason)
            }
            _ => log::info!("{} -> {}: {}", t.from.as_str(), t.to.as_str(), t.reason),
        }
        let _ = self.state.publish(StringMsg { data: text });
    }
}

fn main() {
    install_panic_hook();
    let mut node = RosNode::init(NODE_NAME, declare);
    if let Err(e) = run(&mut node) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
}

fn read_params(node: &RosNode) -> anyhow::Result<Params> {
    Ok(Params {
        urdf_path: node.param("urdf_path")?,
        publish_rate_hz: node.param("publish_rate_hz")?,
        state_publish_rate_hz: node.param("state_publish_rate_hz")?,
        robot_domain_id: node.param("robot_domain_id")?,
        network_interface: node.param("network_interface")?,
        lowcmd_topic: node.param("lowcmd_topic")?,
        lowstate_topic: node.param("lowstate_topic")?,
        imu_frame: node.param("imu_frame")?,
        publish_world_tf: node.param("publish_world_tf")?,
    })
}

fn run(node: &mut RosNode) -> anyhow::Result<()> {
    let p = read_params(node)?;
    if !p.network_interface.is_empty() && p.robot_domain_id < 0 {
        eprintln!("error: parameter 'network_interface' needs 'robot_domain_id' >= 0 (the robot's DDS domain, 0 on a G1)");
        std::process::exit(node_runtime::node::EXIT_USAGE);
    }
    let urdf_path = if p.urdf_path.is_empty() {
        DEFAULT_URDF.to_string()
    } else {
        p.urdf_path.clone()
    };
    let urdf_text = std::fs::read_to_string(&urdf_path)
        .with_context(|| format!("parameter 'urdf_path': cannot read {urdf_path}"))?;
    let model = Model::from_urdf_str(&urdf_text)
        .and_then(|m| m.with_joint_order(&G1_MOTOR_JOINT_NAMES))
        .with_context(|| {
            format!("parameter 'urdf_path': {urdf_path} is not a G1 29-DoF description")
        })?;
    let mut chain = SafetyChain::try_new(
        safety_config(node, &model)
            .with_context(|| format!("safety configuration from {urdf_path}"))?,
    )?;
    let mut fk = Data::new(&model);
    let head_link = model
        .link("head_link")
        .context("the URDF has no head_link")?;

    // Robot side: on the ROS participant, or on a participant of its own (domain, interface).
    let lowcmd_qos = qos::reliable();
    let lowstate_qos = qos::sensor(LOWSTATE_QUEUE);
    let mut robot_link = None;
    let (lowcmd, lowstate): (Publisher<LowCmd>, Subscription<LowState>) = if p.robot_domain_id < 0 {
        (
            node.create_publisher::<LowCmd>(&p.lowcmd_topic, lowcmd_qos)?,
            node.create_subscription::<LowState>(&p.lowstate_topic, lowstate_qos)?,
        )
    } else {
        let (context, mut robot) =
            g1_bridge::robot::robot_node(p.robot_domain_id as u16, &p.network_interface)?;
        let name = |t: &str| Name::parse(t).map_err(|e| anyhow::anyhow!("topic name {t}: {e:?}"));
        let cmd_topic =
            robot.create_topic(&name(&p.lowcmd_topic)?, topic_type::<LowCmd>(), &lowcmd_qos)?;
        let state_topic = robot.create_topic(
            &name(&p.lowstate_topic)?,
            topic_type::<LowState>(),
            &lowstate_qos,
        )?;
        let pair = (
            Publisher::plain(robot.create_publisher(&cmd_topic, Some(lowcmd_qos))?),
            robot.create_subscription(&state_topic, Some(lowstate_qos))?,
        );
        log::info!(
            "robot link on DDS domain {}{}",
            p.robot_domain_id,
            if p.network_interface.is_empty() {
                String::new()
            } else {
                format!(", interface {}", p.network_interface)
            }
        );
        robot_link = Some((context, robot));
        pair
    };
    let outputs = Outputs {
        lowcmd,
        state: node.create_publisher::<StringMsg>("g1_bridge/state", qos::latched())?,
        joint_states: node.create_publisher::<JointState>(
            "joint_states",
            qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
        )?,
        imu: node.create_publisher::<Imu>("imu", qos::sensor(qos::SENSOR_DEFAULT_DEPTH))?,
        tf: node.create_publisher::<TFMessage>("/tf", qos::sensor(qos::SENSOR_DEFAULT_DEPTH))?,
        diagnostics: node
            .create_publisher::<DiagnosticArray>("g1_bridge/diagnostics", qos::reliable())?,
    };
    let tf_static = node.create_publisher::<TFMessage>("/tf_static", qos::latched())?;
    let description = node.create_publisher::<StringMsg>("robot_description", qos::latched())?;
    let (commands, command_drops) =
        node.create_checked_subscription::<JointCommand>("joint_command", qos::reliable())?;
    let estop = node.create_subscription::<Bool>("estop", qos::latched())?;
    let (head_poses, head_drops) = node.create_checked_subscription::<PoseStamped>(
        "localization/head_pose",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let arm = node.create_service::<SetBoolRequest, SetBoolResponse>("g1_bridge/arm")?;

    description
        .publish(StringMsg {
            data: urdf_text.clone(),
        })
        .ok();
    let stamp0 = node.now();
    tf_static
        .publish(TFMessage {
            transforms: joint_transforms(&model, &[], false, &stamp0),
        })
        .ok();
    outputs
        .state
        .publish(StringMsg {
            data: BridgeState::Passive.as_str().into(),
        })
        .ok();
    log::info!(
        "PASSIVE: streaming zero-gain LowCmd on {} until armed (g1_bridge/arm)",
        p.lowcmd_topic
    );

    let throttle = Throttle::new(node_runtime::logging::DEFAULT_THROTTLE_PERIOD);
    // The watchdogs' time: the wall clock; in lockstep the simulator's (it may pause for a slow
    // node, and a paused world is not a stale one).
    let clock_start = Instant::now();
    let watchdog_clock = node.lockstep().map(|_| node.clock().clone());
    let now_s = || match &watchdog_clock {
        Some(sim) => sim.now_secs(),
        None => clock_start.elapsed().as_secs_f64(),
    };
    let mut tick = node.named_rate("lowcmd", p.publish_rate_hz);
    let lockstep = node.lockstep();
    let mut last_state_publish_s = f64::NEG_INFINITY;
    let mut last_diagnostics_s = f64::NEG_INFINITY;
    let mut last_writer_check_s = f64::NEG_INFINITY;
    let mut reported_not_following = false;
    let mut warned_other_writers = 0usize;
    let mut head_pose: Option<(Isometry3<f64>, msgs::builtin_interfaces::msg::Time)> = None;
    let mut lowstates = 0u64;
    // Lockstep: the time of the last LowCmd sent and how many were sent at that time.
    let mut lowcmd_number: (msgs::builtin_interfaces::msg::Time, u32) = Default::default();
    let own_prefix = robot_link
        .as_ref()
        .map(|(c, _): &(node_runtime::ros2_client::Context, _)| {
            c.domain_participant().guid().prefix
        })
        .unwrap_or_else(|| node.context().domain_participant().guid().prefix);
    let participant = robot_link
        .as_ref()
        .map(|(c, _)| c.domain_participant())
        .unwrap_or_else(|| node.context().domain_participant());
    let lowcmd_dds_topic = format!("rt{}", p.lowcmd_topic);
    let test_panic_after_s: Option<f64> = std::env::var(TEST_PANIC_ENV)
        .ok()
        .and_then(|v| v.parse().ok());
    let mut active_since_s: Option<f64> = None;

    // A panic in the loop unwinds to here (and one in another thread sets PANICKED, which the loop
    // checks): either way the shutdown damping below still goes out.
    let main_loop = async {
        let lowstate_stream = lowstate.async_stream();
        let command_stream = commands.async_stream();
        let estop_stream = estop.async_stream();
        let head_stream = head_poses.async_stream();
        let arm_stream = arm.receive_request_stream();
        futures::pin_mut!(
            lowstate_stream,
            command_stream,
            estop_stream,
            head_stream,
            arm_stream
        );
        loop {
            let mut send_now = false;
            // Lockstep: the stamp of the joint_command handled in this round, answered once the
            // LowCmd that carries it is out.
            let mut command_stamp: Option<msgs::builtin_interfaces::msg::Time> = None;
            futures::select! {
                r = lowstate_stream.select_next_some() => {
                    let Ok((state, _)) = r else { continue };
                    let t = now_s();
                    match chain.on_lowstate(t, &state) {
                        Ok(transition) => {
                            lowstates += 1;
                            if let Some(tr) = transition { outputs.report(&tr, chain.damping_reason().map(|r| r.to_string()).as_deref()); }
                            if t - last_state_publish_s >= 1.0 / p.state_publish_rate_hz {
                                last_state_publish_s = t;
                                publish_state(&outputs, &model, &mut fk, head_link, &state, head_pose.as_ref(), &p, node.now());
                            }
                        }
                        Err(why) => throttle.log(log::Level::Warn, "lowstate", format_args!("{why}: ignored")),
                    }
                    // Lockstep: this LowState is answered (joint_states and imu for it are out).
                    if let Some(l) = &lockstep {
                        l.answered_tick("lowstate", LOCKSTEP_LOWSTATE_TOPIC, state.tick, node.now());
                    }
                },
                r = command_stream.select_next_some() => {
                    let Ok((cmd, info)) = r else { continue };
                    command_stamp = Some(cmd.header.stamp.clone());
                    let writer = WriterId(info.publisher_gid().to_bytes16());
                    match chain.on_command_from(now_s(), &cmd, Some(writer)) {
                        Ok(transition) => {
                            if let Some(tr) = transition {
                                let why = match chain.damping_reason() {
                                    Some(SafetyEvent::SecondWriter(w)) => Invalid { reason: DropReason::Other, detail: format!("joint_command from a second writer ({w})") },
                                    _ => Invalid { reason: DropReason::NonFinite, detail: "joint_command: non-finite value".into() },
                                };
                                command_drops.drop_message(&why);
                                outputs.report(&tr, chain.damping_reason().map(|r| r.to_string()).as_deref());
                            } else {
                                command_drops.accept();
                            }
                            send_now = true;
                        }
                        Err(why) => {
                            command_drops.drop_message(&Invalid { reason: DropReason::Malformed, detail: why.to_string() });
                        }
                    }
                },
                r = estop_stream.select_next_some() => {
                    let Ok((msg, _)) = r else { continue };
                    if let Some(tr) = chain.on_estop(now_s(), msg.data) { outputs.report(&tr, Some("estop")); }
                    send_now = true;
                },
                r = head_stream.select_next_some() => {
                    let Ok((msg, _)) = r else { continue };
                    match drops::check_pose_stamped(&msg).and_then(|_| msg.pose.to_isometry().map_err(|e| Invalid { reason: DropReason::Other, detail: e.to_string() })) {
                        Ok(pose) => { head_drops.accept(); head_pose = Some((pose, msg.header.stamp)); }
                        Err(why) => head_drops.drop_message(&why),
                    }
                },
                r = arm_stream.select_next_some() => {
                    let Ok((id, Wire(req))) = r else { continue };
                    let (success, message) = match chain.arm(now_s(), req.data) {
                        Ok(Some(tr)) => { let m = tr.reason.clone(); outputs.report(&tr, None); (true, m) }
                        Ok(None) => (true, format!("already {}", chain.state().as_str())),
                        Err(e) => { log::warn!("{e}"); (false, e.to_string()) }
                    };
                    if let Err(e) = arm.async_send_response(id, Wire(SetBoolResponse { success, message })).await {
                        log::warn!("arm response not sent: {e:?}");
                    }
                    send_now = true;
                },
                alive = tick.sleep().fuse() => {
                    if !alive { break; }
                    send_now = true;
                },
            }
            if PANICKED.load(Ordering::SeqCst) {
                anyhow::bail!("stopping after a panic: {}", panic_message());
            }
            if let Some(after) = test_panic_after_s {
                if chain.state() != BridgeState::Active {
                    active_since_s = None;
                } else if now_s() - *active_since_s.get_or_insert(now_s()) >= after {
                    panic!("{TEST_PANIC_ENV} reached (test of the panic path)");
                }
            }
            let answer_command = |stamp: Option<msgs::builtin_interfaces::msg::Time>| {
                if let (Some(l), Some(stamp)) = (&lockstep, stamp) {
                    l.answered("joint_command", LOCKSTEP_COMMAND_TOPIC, stamp);
                }
            };
            if !send_now {
                answer_command(command_stamp);
                continue;
            }
            let t = now_s();
            let (mut cmd, transition) = chain.tick(t);
            if let Some(l) = &lockstep {
                let sent_at = node.now();
                lowcmd_number = if sent_at == lowcmd_number.0 {
                    (sent_at, lowcmd_number.1 + 1)
                } else {
                    (sent_at, 0)
                };
                cmd.reserve[0] = lowcmd_number.0.sec as u32;
                cmd.reserve[1] = lowcmd_number.0.nanosec;
                cmd.reserve[2] = lowcmd_number.1;
                cmd.seal();
                l.record_published(LOCKSTEP_LOWCMD_TOPIC, lowcmd_number.0.clone());
            }
            outputs.send(cmd, &throttle);
            answer_command(command_stamp);
            if let Some(tr) = transition {
                outputs.report(
                    &tr,
                    chain.damping_reason().map(|r| r.to_string()).as_deref(),
                );
            }
            if chain.not_following() && !reported_not_following {
                reported_not_following = true;
                let text = "ACTIVE: not following: the joints do not follow the commands. Likely causes: the robot is not in \
                            debug (low-level) mode (put it there with the remote: L2+R2, then L2+A), or another controller \
                            is publishing on rt/lowcmd";
                log::error!("{text}");
                let _ = outputs.state.publish(StringMsg { data: text.into() });
            } else if !chain.not_following()
                && reported_not_following
                && chain.state() == BridgeState::Active
            {
                reported_not_following = false;
                let _ = outputs.state.publish(StringMsg {
                    data: "ACTIVE".into(),
                });
            }
            if t - last_writer_check_s >= 1.0 {
                last_writer_check_s = t;
                let others = participant
                    .discovered_writers()
                    .iter()
                    .filter(|w| {
                        w.publication_topic_data.topic_name == lowcmd_dds_topic
                            && w.writer_proxy.remote_writer_guid.prefix != own_prefix
                    })
                    .count();
                if others > warned_other_writers {
                    log::warn!(
                        "{others} other writer(s) on {lowcmd_dds_topic}: another controller is commanding the robot; \
                         the motors will receive both streams"
                    );
                }
                warned_other_writers = others;
            }
            if t - last_diagnostics_s >= 1.0 {
                last_diagnostics_s = t;
                let c = &chain.counters;
                let level = match chain.state() {
                    BridgeState::Damping => DiagnosticStatus::WARN,
                    _ if chain.not_following() || warned_other_writers > 0 => {
                        DiagnosticStatus::ERROR
                    }
                    _ => DiagnosticStatus::OK,
                };
                let kv = |k: &str, v: String| KeyValue {
                    key: k.into(),
                    value: v,
                };
                let status = DiagnosticStatus {
                    level,
                    name: format!("{}: safety chain", node.fully_qualified_name()),
                    message: chain.state().as_str().into(),
                    hardware_id: "unitree_g1".into(),
                    values: vec![
                        kv(
                            "damping_reason",
                            chain
                                .damping_reason()
                                .map(|r| r.to_string())
                                .unwrap_or_default(),
                        ),
                        kv("lowstate_received", lowstates.to_string()),
                        kv("lowstate_bad_crc", c.lowstate_bad_crc.to_string()),
                        kv("lowstate_non_finite", c.lowstate_non_finite.to_string()),
                        kv("lowstate_out_of_range", c.lowstate_out_of_range.to_string()),
                        kv("commands_rejected", c.commands_rejected.to_string()),
                        kv(
                            "commands_second_writer",
                            c.commands_second_writer.to_string(),
                        ),
                        kv("lowcmd_sanitised", c.lowcmd_sanitised.to_string()),
                        kv("commands_clamped", c.commands_clamped.to_string()),
                        kv("damping_entries", c.damping_entries.to_string()),
                        kv("not_following", chain.not_following().to_string()),
                        kv("other_lowcmd_writers", warned_other_writers.to_string()),
                    ],
                };
                let _ = outputs.diagnostics.publish(DiagnosticArray {
                    header: Header {
                        stamp: node.now(),
                        frame_id: String::new(),
                    },
                    status: vec![status, node.drop_status()],
                });
            }
        }
        Ok(())
    };
    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| node.run(main_loop)));
    // Whatever ended the loop (a signal, an error, a panic), leave the motors damped.
    let (why, result) = match run {
        Ok(r) if PANICKED.load(Ordering::SeqCst) => (SafetyEvent::Panic(panic_message()), r),
        Ok(r) => (SafetyEvent::Shutdown, r),
        Err(_) => {
            let m = panic_message();
            (
                SafetyEvent::Panic(m.clone()),
                Err(anyhow::anyhow!("panic: {m}")),
            )
        }
    };
    shutdown_damping(&mut chain, &outputs, &throttle, why, now_s);
    drop(robot_link);
    result
}

/// DAMPING from any state, reported, and [`SHUTDOWN_DAMPING_REPEATS`] damping LowCmds sent.
fn shutdown_damping(
    chain: &mut SafetyChain,
    outputs: &Outputs,
    throttle: &Throttle,
    why: SafetyEvent,
    now_s: impl Fn() -> f64,
) {
    let detail = why.to_string();
    let panicked = matches!(why, SafetyEvent::Panic(_));
    match chain.force_damping(why) {
        Some(tr) => outputs.report(&tr, Some(&detail)),
        // Already DAMPING: a panic is still worth its own report.
        None if panicked => {
            log::error!("DAMPING: {detail}");
            let _ = outputs.state.publish(StringMsg {
                data: format!("DAMPING: {detail}"),
            });
        }
        None => {}
    }
    for _ in 0..SHUTDOWN_DAMPING_REPEATS {
        let (cmd, _) = chain.tick(now_s());
        outputs.send(cmd, throttle);
        std::thread::sleep(SHUTDOWN_DAMPING_SPACING);
    }
}

#[allow(clippy::too_many_arguments)]
fn publish_state(
    out: &Outputs,
    model: &Model,
    fk: &mut Data,
    head_link: usize,
    state: &LowState,
    head_pose: Option<&(Isometry3<f64>, msgs::builtin_interfaces::msg::Time)>,
    p: &Params,
    stamp: msgs::builtin_interfaces::msg::Time,
) {
    let n = G1_MOTOR_JOINT_NAMES.len();
    let q: Vec<f64> = state.motor_state[..n].iter().map(|m| m.q as f64).collect();
    let header = Header {
        stamp: stamp.clone(),
        frame_id: String::new(),
    };
    let _ = out.joint_states.publish(JointState {
        header: header.clone(),
        name: G1_MOTOR_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        position: q.clone(),
        velocity: state.motor_state[..n].iter().map(|m| m.dq as f64).collect(),
        effort: state.motor_state[..n]
            .iter()
            .map(|m| m.tau_est as f64)
            .collect(),
    });
    let [w, x, y, z] = state.imu_state.quaternion.map(|v| v as f64);
    let mut imu = Imu {
        header: Header {
            stamp: stamp.clone(),
            frame_id: p.imu_frame.clone(),
        },
        ..Default::default()
    };
    imu.orientation = msgs::geometry_msgs::msg::Quaternion { x, y, z, w };
    let g = state.imu_state.gyroscope.map(|v| v as f64);
    let a = state.imu_state.accelerometer.map(|v| v as f64);
    imu.angular_velocity = msgs::geometry_msgs::msg::Vector3 {
        x: g[0],
        y: g[1],
        z: g[2],
    };
    imu.linear_acceleration = msgs::geometry_msgs::msg::Vector3 {
        x: a[0],
        y: a[1],
        z: a[2],
    };
    let _ = out.imu.publish(imu);
    let mut transforms = joint_transforms(model, &q, true, &stamp);
    if p.publish_world_tf {
        if let Some((head_in_world, _)) = head_pose {
            if fk.forward(model, &Isometry3::identity(), &q).is_ok() {
                let pelvis_in_world = head_in_world * fk.link_pose(head_link).inverse();
                transforms.push(transform(
                    "world",
                    &model.links()[0].name,
                    &pelvis_in_world,
                    &stamp,
                ));
            }
        }
    }
    let _ = out.tf.publish(TFMessage { transforms });
}
