//! The safety chain between the controller and the motors (DESIGN.md, "Safety chain").
//!
//! ```text
//!  PASSIVE ──arm──► RAMP ──ramp_s elapsed──► ACTIVE
//!     ▲               │                        │
//!     └──disarm───────┴──────► DAMPING ◄───────┘   on estop, command timeout, stale/bad LowState,
//!                                 │                 non-finite command or output, a second
//!                                 │                 joint_command writer, remote damping button
//!                                 └──arm──► RAMP    (latched until re-armed)
//! ```
//!
//! Every LowCmd leaves [`SafetyChain::tick`] freshly built and sealed (CRC over a zero-padded packed
//! buffer), with `mode` 1 on the body motors and LowState's `mode_machine` echoed.
//!
//! Nothing here panics on any input, and every field of every LowCmd is finite: a LowState with a
//! non-finite (or implausible) value is rejected like one with a bad CRC, the configuration is
//! validated once ([`SafetyConfig::validate`]), every clamp goes through [`clamp`] (which cannot
//! panic), and a non-finite target sends the chain to DAMPING before the LowCmd is built; [`LowCmd`]
//! building replaces any remaining non-finite motor command with the damping one.

use msgs::head_msgs::msg::JointCommand;
use msgs::unitree::{Remote, MOTOR_SLOTS};
use msgs::unitree_hg::msg::{LowCmd, LowState};

/// `motor_cmd[i].mode` that enables a motor (Unitree hg).
pub const MOTOR_MODE_ENABLE: u8 = 1;
/// `mode_pr` for series (pitch/roll) control of the ankles and waist, as the deployment sets it.
pub const MODE_PR_SERIES: u8 = 0;
/// A measured joint position further than this outside the URDF limits is implausible (an encoder or
/// transport fault): such a LowState is rejected.
pub const MEASURED_Q_MARGIN_RAD: f64 = 0.5;

/// The DDS writer of a `joint_command` sample (its GUID), to tell two publishers apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WriterId(pub [u8; 16]);

impl std::fmt::Display for WriterId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, b) in self.0.iter().enumerate() {
            if i == 12 {
                f.write_str(".")?;
            }
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BridgeState {
    Passive,
    Ramp,
    Active,
    Damping,
}

impl BridgeState {
    /// The word published on `g1_bridge/state`.
    pub fn as_str(&self) -> &'static str {
        match self {
            BridgeState::Passive => "PASSIVE",
            BridgeState::Ramp => "RAMP",
            BridgeState::Active => "ACTIVE",
            BridgeState::Damping => "DAMPING",
        }
    }
}

/// Limits of one motor, from the URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorLimits {
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub velocity_rad_s: f64,
    pub effort_nm: f64,
    pub kp_max: f64,
    pub kd_max: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// Joint names in motor order (`motor_cmd[i]` drives `joint_names[i]`).
    pub joint_names: Vec<String>,
    pub limits: Vec<MotorLimits>,
    /// Time to move from the measured pose to the first commanded pose after arming.
    pub ramp_s: f64,
    /// No `joint_command` for this long while RAMP/ACTIVE → DAMPING.
    pub command_timeout_s: f64,
    /// No valid `rt/lowstate` for this long while RAMP/ACTIVE → DAMPING.
    pub lowstate_timeout_s: f64,
    /// Damping gain in DAMPING (N m s/rad).
    pub damping_kd: f64,
    /// Arming needs a command younger than this.
    pub arm_command_max_age_s: f64,
    /// "Not following": while ACTIVE with stiffness, a joint error above this ...
    pub not_following_error_rad: f64,
    /// ... on a majority of stiff joints for this long is reported.
    pub not_following_s: f64,
    /// Remote buttons that force DAMPING (bitmask of `Remote::BUTTON_*`; 0 disables).
    pub damping_buttons: u16,
    /// Estop heartbeat: while RAMP/ACTIVE, no `estop` message for this long → DAMPING, and arming needs
    /// one this recent, so a lost operator link (or a dead estop publisher) is noticed. 0: off (the estop
    /// is then latched: its last message holds).
    pub estop_heartbeat_timeout_s: f64,
}

/// A configuration the chain refuses (one line, naming the value).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Largest magnitude that survives the conversion to the f32 fields of LowCmd.
const F32_MAX: f64 = f32::MAX as f64;

/// `age <= limit`; false for a NaN age, which is therefore stale.
fn fresh(age: f64, limit: f64) -> bool {
    age <= limit
}

fn finite_f32(x: f64) -> bool {
    x.is_finite() && x.abs() <= F32_MAX
}

/// `x` clamped to `[lo, hi]`, NaN (never a panic) when the bounds are NaN or `lo > hi`, or `x` is NaN.
/// `f64::clamp` panics on such bounds; every clamp of the chain goes through this one, and a NaN
/// result sends the chain to DAMPING.
pub fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    if lo <= hi {
        x.clamp(lo, hi)
    } else {
        f64::NAN
    }
}

impl SafetyConfig {
    /// Checks every limit and parameter the chain computes with: finite (and within f32), lower ≤
    /// upper, positive speed limits and timeouts, non-negative gains. The error names the value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |what: String| Err(ConfigError(what));
        if self.joint_names.len() != self.limits.len() {
            return bad(format!(
                "{} joint names but {} joint limits",
                self.joint_names.len(),
                self.limits.len()
            ));
        }
        if self.joint_names.len() > MOTOR_SLOTS {
            return bad(format!(
                "{} joints for {MOTOR_SLOTS} motor slots",
                self.joint_names.len()
            ));
        }
        for (k, name) in self.joint_names.iter().enumerate() {
            if self.joint_names[..k].contains(name) {
                return bad(format!("joint {name} appears twice in the motor map"));
            }
        }
        for (name, l) in self.joint_names.iter().zip(&self.limits) {
            for (field, v, min) in [
                ("lower limit", l.lower_rad, f64::NEG_INFINITY),
                ("upper limit", l.upper_rad, f64::NEG_INFINITY),
                ("velocity limit", l.velocity_rad_s, 0.0),
                ("effort limit", l.effort_nm, 0.0),
                ("kp_max", l.kp_max, 0.0),
                ("kd_max", l.kd_max, 0.0),
            ] {
                if !v.is_finite() {
                    return bad(format!("joint {name}: {field} {v} is not a finite number"));
                }
                if !finite_f32(v) {
                    return bad(format!("joint {name}: {field} {v:e} is too large"));
                }
                if v < min {
                    return bad(format!("joint {name}: {field} {v} is negative"));
                }
            }
            if l.lower_rad > l.upper_rad {
                return bad(format!(
                    "joint {name}: lower limit {} is above upper limit {}",
                    l.lower_rad, l.upper_rad
                ));
            }
            if l.velocity_rad_s == 0.0 {
                return bad(format!("joint {name}: velocity limit is 0"));
            }
        }
        for (field, v, positive) in [
            ("ramp_s", self.ramp_s, false),
            ("command_timeout_s", self.command_timeout_s, true),
            ("lowstate_timeout_s", self.lowstate_timeout_s, true),
            ("damping_kd", self.damping_kd, false),
            ("arm_command_max_age_s", self.arm_command_max_age_s, true),
            (
                "not_following_error_rad",
                self.not_following_error_rad,
                false,
            ),
            ("not_following_s", self.not_following_s, false),
            (
                "estop_heartbeat_timeout_s",
                self.estop_heartbeat_timeout_s,
                false,
            ),
        ] {
            if !finite_f32(v) || v < 0.0 || (positive && v == 0.0) {
                return bad(format!(
                    "parameter {field} {v:e} must be a finite {} number",
                    if positive { "positive" } else { "non-negative" }
                ));
            }
        }
        Ok(())
    }
}

/// Why something was refused or why the chain went to DAMPING.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyEvent {
    #[error("estop")]
    Estop,
    #[error("no estop heartbeat for {0:.3} s (timeout {1:.3} s)")]
    EstopSilent(f64, f64),
    #[error("no joint_command for {0:.3} s (timeout {1:.3} s)")]
    CommandTimeout(f64, f64),
    #[error("no valid rt/lowstate for {0:.3} s (timeout {1:.3} s)")]
    LowStateStale(f64, f64),
    #[error("non-finite value in joint_command field {0}")]
    NonFiniteCommand(&'static str),
    /// A computed LowCmd field was not finite (or beyond f32): that motor, and then all, damped.
    #[error("non-finite {field} computed for motor {motor} ({joint}): damped")]
    NonFiniteOutput {
        motor: usize,
        joint: String,
        field: &'static str,
    },
    #[error("a second joint_command writer ({0})")]
    SecondWriter(WriterId),
    #[error("no joint_command in force")]
    NoCommand,
    #[error("panic: {0}")]
    Panic(String),
    #[error("remote damping button pressed")]
    RemoteButton,
    #[error("disarmed")]
    Disarmed,
    #[error("the bridge is shutting down")]
    Shutdown,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("rt/lowstate CRC mismatch (got {got:#010x}, computed {computed:#010x})")]
    BadLowStateCrc { got: u32, computed: u32 },
    #[error("rt/lowstate: non-finite {0}")]
    NonFiniteLowState(String),
    #[error("rt/lowstate: {0}")]
    LowStateOutOfRange(String),
    #[error("joint_command: {0}")]
    BadCommand(String),
    #[error("arm refused: {0}")]
    ArmRefused(String),
}

#[derive(Debug, Clone, Copy)]
struct MotorTarget {
    q: f64,
    dq: f64,
    tau: f64,
    kp: f64,
    kd: f64,
}

const ZERO_TARGET: MotorTarget = MotorTarget {
    q: 0.0,
    dq: 0.0,
    tau: 0.0,
    kp: 0.0,
    kd: 0.0,
};

/// Counters for diagnostics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SafetyCounters {
    pub lowstate_bad_crc: u64,
    /// LowStates rejected for a NaN/inf in a value the bridge uses (motor q, dq, tau_est; IMU).
    pub lowstate_non_finite: u64,
    /// LowStates rejected for a joint position beyond its limits by more than [`MEASURED_Q_MARGIN_RAD`].
    pub lowstate_out_of_range: u64,
    /// `joint_command`s from a second writer while RAMP/ACTIVE.
    pub commands_second_writer: u64,
    /// Motor commands replaced by the damping one because a field was not finite when built.
    pub lowcmd_sanitised: u64,
    pub commands_rejected: u64,
    pub commands_clamped: u64,
    pub damping_entries: u64,
}

pub struct SafetyChain {
    config: SafetyConfig,
    state: BridgeState,
    /// Why the chain is in DAMPING (latched).
    damping_reason: Option<SafetyEvent>,
    estop: bool,
    /// When the latest `estop` message arrived (the heartbeat).
    last_estop_s: Option<f64>,
    mode_machine: u8,
    measured_q: Option<Vec<f64>>,
    last_lowstate_s: Option<f64>,
    /// Why the most recent LowState was rejected (cleared by a valid one).
    last_lowstate_rejection: Option<Rejection>,
    /// The writer of the latest `joint_command` (locked while RAMP/ACTIVE).
    command_writer: Option<WriterId>,
    /// Another writer seen before `command_writer` took over, and when it last wrote.
    previous_writer: Option<(WriterId, f64)>,
    command: Option<Vec<MotorTarget>>,
    last_command_s: Option<f64>,
    ramp_from: Vec<f64>,
    ramp_start_s: f64,
    /// The last position sent per motor and when, for the joint-speed clamp.
    last_sent_q: Option<Vec<f64>>,
    last_sent_s: f64,
    /// What the joint-speed clamp limits from: the last position sent at an instant before the
    /// current one. Several LowCmds at one instant (a tick and a command arriving at the same
    /// simulated time) are alternatives, each limited from the same earlier one, so the last one sent
    /// does not depend on which came first (measured: in lockstep, the second LowCmd of an instant
    /// stood still at dt 0 in one run and moved in another).
    slew_from_q: Option<Vec<f64>>,
    slew_from_s: f64,
    not_following_since_s: Option<f64>,
    not_following: bool,
    pub counters: SafetyCounters,
}

/// What changed in one call, for the node to log and publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub from: BridgeState,
    pub to: BridgeState,
    pub reason: String,
}

impl SafetyChain {
    /// A chain for a configuration [`SafetyConfig::validate`] accepts; panics otherwise (use
    /// [`SafetyChain::try_new`] for configurations from outside).
    pub fn new(config: SafetyConfig) -> Self {
        match Self::try_new(config) {
            Ok(c) => c,
            Err(e) => panic!("invalid safety configuration: {e}"),
        }
    }

    /// A chain, or why the configuration is refused.
    pub fn try_new(config: SafetyConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(SafetyChain {
            config,
            state: BridgeState::Passive,
            damping_reason: None,
            estop: false,
            last_estop_s: None,
            mode_machine: 0,
            measured_q: None,
            last_lowstate_s: None,
            last_lowstate_rejection: None,
            command_writer: None,
            previous_writer: None,
            command: None,
            last_command_s: None,
            ramp_from: Vec::new(),
            ramp_start_s: 0.0,
            last_sent_q: None,
            last_sent_s: 0.0,
            slew_from_q: None,
            slew_from_s: 0.0,
            not_following_since_s: None,
            not_following: false,
            counters: SafetyCounters::default(),
        })
    }

    pub fn state(&self) -> BridgeState {
        self.state
    }

    pub fn damping_reason(&self) -> Option<&SafetyEvent> {
        self.damping_reason.as_ref()
    }

    /// True while ACTIVE and the joints have not followed the commands for `not_following_s`.
    pub fn not_following(&self) -> bool {
        self.not_following
    }

    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Motor index of a joint name.
    pub fn motor_index(&self, joint: &str) -> Option<usize> {
        self.config.joint_names.iter().position(|n| n == joint)
    }

    fn enter(&mut self, to: BridgeState, reason: String) -> Option<Transition> {
        if self.state == to {
            return None;
        }
        let t = Transition {
            from: self.state,
            to,
            reason,
        };
        self.state = to;
        self.not_following = false;
        self.not_following_since_s = None;
        Some(t)
    }

    fn damp(&mut self, why: SafetyEvent) -> Option<Transition> {
        if matches!(self.state, BridgeState::Damping) {
            return None;
        }
        self.counters.damping_entries += 1;
        let reason = why.to_string();
        self.damping_reason = Some(why);
        self.enter(BridgeState::Damping, reason)
    }

    /// A LowState from the robot. A bad CRC, a non-finite value the bridge uses (body motors' q, dq,
    /// tau_est; the IMU's quaternion, gyroscope, accelerometer) or a joint position far outside its
    /// limits rejects it (counted): it is not stored, so without valid ones the lowstate watchdog
    /// damps, and arming is refused while the latest one was rejected.
    pub fn on_lowstate(
        &mut self,
        now_s: f64,
        state: &LowState,
    ) -> Result<Option<Transition>, Rejection> {
        if let Err(why) = self.check_lowstate(state) {
            match why {
                Rejection::BadLowStateCrc { .. } => self.counters.lowstate_bad_crc += 1,
                Rejection::NonFiniteLowState(_) => self.counters.lowstate_non_finite += 1,
                _ => self.counters.lowstate_out_of_range += 1,
            }
            self.last_lowstate_rejection = Some(why.clone());
            return Err(why);
        }
        self.last_lowstate_rejection = None;
        self.mode_machine = state.mode_machine;
        let n = self.config.joint_names.len();
        self.measured_q = Some(state.motor_state[..n].iter().map(|m| m.q as f64).collect());
        self.last_lowstate_s = Some(now_s);
        let buttons = self.config.damping_buttons;
        if buttons != 0 && Remote::parse(&state.wireless_remote).buttons & buttons != 0 {
            return Ok(self.damp(SafetyEvent::RemoteButton));
        }
        Ok(None)
    }

    fn check_lowstate(&self, state: &LowState) -> Result<(), Rejection> {
        let computed = state.compute_crc();
        if computed != state.crc {
            return Err(Rejection::BadLowStateCrc {
                got: state.crc,
                computed,
            });
        }
        let imu = &state.imu_state;
        for (field, values) in [
            ("imu quaternion", &imu.quaternion[..]),
            ("imu gyroscope", &imu.gyroscope[..]),
            ("imu accelerometer", &imu.accelerometer[..]),
        ] {
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(Rejection::NonFiniteLowState(format!("{field} ({v})")));
            }
        }
        let joints = self.config.joint_names.iter().zip(&self.config.limits);
        for (i, ((name, lim), m)) in joints.zip(&state.motor_state).enumerate() {
            for (field, v) in [("q", m.q), ("dq", m.dq), ("tau_est", m.tau_est)] {
                if !v.is_finite() {
                    return Err(Rejection::NonFiniteLowState(format!(
                        "motor {i} ({name}) {field} ({v})"
                    )));
                }
            }
            let q = m.q as f64;
            if q < lim.lower_rad - MEASURED_Q_MARGIN_RAD
                || q > lim.upper_rad + MEASURED_Q_MARGIN_RAD
            {
                return Err(Rejection::LowStateOutOfRange(format!(
                    "motor {i} ({name}) q {q:.3} rad is more than {MEASURED_Q_MARGIN_RAD} rad outside its limits [{:.3}, {:.3}]",
                    lim.lower_rad, lim.upper_rad
                )));
            }
        }
        Ok(())
    }

    /// A `joint_command` whose writer is not known (see [`SafetyChain::on_command_from`]).
    pub fn on_command(
        &mut self,
        now_s: f64,
        cmd: &JointCommand,
    ) -> Result<Option<Transition>, Rejection> {
        self.on_command_from(now_s, cmd, None)
    }

    /// A `joint_command` from DDS writer `writer`. Joints are matched by name; names not in the motor
    /// map are an error, joints the command leaves out keep their previous target (or hold the
    /// measured position). A non-finite value sends the chain to DAMPING, and so does, while
    /// RAMP/ACTIVE, a command from another writer than the one armed with (it is not applied).
    pub fn on_command_from(
        &mut self,
        now_s: f64,
        cmd: &JointCommand,
        writer: Option<WriterId>,
    ) -> Result<Option<Transition>, Rejection> {
        if let Some(w) = writer {
            match self.command_writer {
                Some(current) if current != w => {
                    if matches!(self.state, BridgeState::Ramp | BridgeState::Active) {
                        self.counters.commands_second_writer += 1;
                        self.counters.commands_rejected += 1;
                        // Remembered, so that re-arming is refused while both keep writing.
                        self.previous_writer = Some((w, now_s));
                        return Ok(self.damp(SafetyEvent::SecondWriter(w)));
                    }
                    let last = self.last_command_s.unwrap_or(now_s);
                    self.previous_writer = Some((current, last));
                    self.command_writer = Some(w);
                }
                Some(_) => {}
                None => self.command_writer = Some(w),
            }
        }
        let n = cmd.name.len();
        for (field, len) in [
            ("position", cmd.position.len()),
            ("velocity", cmd.velocity.len()),
            ("effort", cmd.effort.len()),
            ("kp", cmd.kp.len()),
            ("kd", cmd.kd.len()),
        ] {
            // Empty velocity/effort mean zero, as in sensor_msgs/JointState; the rest must match `name`.
            let optional = matches!(field, "velocity" | "effort");
            if len != n && !(optional && len == 0) {
                self.counters.commands_rejected += 1;
                return Err(Rejection::BadCommand(format!(
                    "{field} has {len} values for {n} names"
                )));
            }
        }
        for (field, values) in [
            ("position", &cmd.position),
            ("velocity", &cmd.velocity),
            ("effort", &cmd.effort),
            ("kp", &cmd.kp),
            ("kd", &cmd.kd),
        ] {
            if values.iter().any(|v| !v.is_finite()) {
                self.counters.commands_rejected += 1;
                return Ok(self.damp(SafetyEvent::NonFiniteCommand(field)));
            }
        }
        let mut targets = self.command.clone().unwrap_or_else(|| {
            let hold = self
                .measured_q
                .clone()
                .unwrap_or_else(|| vec![0.0; self.config.joint_names.len()]);
            hold.iter()
                .map(|q| MotorTarget {
                    q: *q,
                    ..ZERO_TARGET
                })
                .collect()
        });
        for (k, name) in cmd.name.iter().enumerate() {
            let Some(i) = self.motor_index(name) else {
                self.counters.commands_rejected += 1;
                return Err(Rejection::BadCommand(format!("unknown joint `{name}`")));
            };
            targets[i] = MotorTarget {
                q: cmd.position[k],
                dq: cmd.velocity.get(k).copied().unwrap_or(0.0),
                tau: cmd.effort.get(k).copied().unwrap_or(0.0),
                kp: cmd.kp[k],
                kd: cmd.kd[k],
            };
        }
        self.command = Some(targets);
        self.last_command_s = Some(now_s);
        Ok(None)
    }

    /// DAMPING now, from any state (used when the bridge stops).
    pub fn force_damping(&mut self, why: SafetyEvent) -> Option<Transition> {
        self.damp(why)
    }

    /// An `estop` message at `now_s`: true damps (latched until false), either value is a heartbeat.
    pub fn on_estop(&mut self, now_s: f64, active: bool) -> Option<Transition> {
        self.estop = active;
        self.last_estop_s = Some(now_s);
        if active {
            self.damp(SafetyEvent::Estop)
        } else {
            None
        }
    }

    /// `g1_bridge/arm`: true starts the ramp from the measured pose (from PASSIVE, or from DAMPING to
    /// re-arm); false goes to DAMPING from RAMP/ACTIVE (and stays PASSIVE from PASSIVE).
    pub fn arm(&mut self, now_s: f64, enable: bool) -> Result<Option<Transition>, Rejection> {
        if !enable {
            return Ok(match self.state {
                BridgeState::Passive | BridgeState::Damping => None,
                _ => self.damp(SafetyEvent::Disarmed),
            });
        }
        if matches!(self.state, BridgeState::Ramp | BridgeState::Active) {
            return Ok(None);
        }
        if self.estop {
            return Err(Rejection::ArmRefused("estop is active".into()));
        }
        if let Some(silent_s) = self.estop_silence(now_s) {
            return Err(Rejection::ArmRefused(format!(
                "no estop heartbeat for {silent_s:.2} s (estop_heartbeat_timeout_s {:.2}; the operator's estop must publish false)",
                self.config.estop_heartbeat_timeout_s
            )));
        }
        if let Some(why) = &self.last_lowstate_rejection {
            return Err(Rejection::ArmRefused(format!(
                "the latest rt/lowstate was rejected ({why}){}",
                if self.measured_q.is_none() {
                    "; no valid one received yet"
                } else {
                    ""
                }
            )));
        }
        let Some(q) = self.measured_q.clone() else {
            return Err(Rejection::ArmRefused(
                "no valid rt/lowstate received yet".into(),
            ));
        };
        if !fresh(self.lowstate_age(now_s), self.config.lowstate_timeout_s) {
            return Err(Rejection::ArmRefused(format!(
                "rt/lowstate is {:.3} s old",
                self.lowstate_age(now_s)
            )));
        }
        if let (Some((other, last_s)), Some(current)) = (self.previous_writer, self.command_writer)
        {
            if now_s - last_s <= self.config.arm_command_max_age_s {
                return Err(Rejection::ArmRefused(format!(
                    "two joint_command writers ({current} and {other}) in the last {:.2} s",
                    self.config.arm_command_max_age_s
                )));
            }
        }
        let fresh = self
            .last_command_s
            .map(|t| now_s - t <= self.config.arm_command_max_age_s)
            .unwrap_or(false);
        if !fresh {
            return Err(Rejection::ArmRefused(format!(
                "no joint_command in the last {:.2} s (start the controller first)",
                self.config.arm_command_max_age_s
            )));
        }
        self.ramp_from = q.clone();
        self.ramp_start_s = now_s;
        self.slew_from_q = Some(q.clone());
        self.slew_from_s = now_s;
        self.last_sent_q = Some(q);
        self.last_sent_s = now_s;
        self.damping_reason = None;
        Ok(self.enter(
            BridgeState::Ramp,
            format!(
                "armed: ramp over {:.2} s to the commanded pose",
                self.config.ramp_s
            ),
        ))
    }

    /// With the heartbeat on, how long `estop` has been silent when that is past its timeout.
    fn estop_silence(&self, now_s: f64) -> Option<f64> {
        let timeout = self.config.estop_heartbeat_timeout_s;
        if timeout <= 0.0 {
            return None;
        }
        let age = self
            .last_estop_s
            .map(|t| now_s - t)
            .unwrap_or(f64::INFINITY);
        (!fresh(age, timeout)).then_some(age)
    }

    fn lowstate_age(&self, now_s: f64) -> f64 {
        self.last_lowstate_s
            .map(|t| now_s - t)
            .unwrap_or(f64::INFINITY)
    }

    /// Runs the watchdogs and builds the LowCmd to send now. Never panics; every field of the LowCmd
    /// is finite.
    pub fn tick(&mut self, now_s: f64) -> (LowCmd, Option<Transition>) {
        let mut transition = None;
        if matches!(self.state, BridgeState::Ramp | BridgeState::Active) {
            let cmd_age = self
                .last_command_s
                .map(|t| now_s - t)
                .unwrap_or(f64::INFINITY);
            let state_age = self.lowstate_age(now_s);
            // `!fresh`: a NaN age is stale too.
            if self.estop {
                transition = self.damp(SafetyEvent::Estop);
            } else if let Some(silent_s) = self.estop_silence(now_s) {
                transition = self.damp(SafetyEvent::EstopSilent(
                    silent_s,
                    self.config.estop_heartbeat_timeout_s,
                ));
            } else if !fresh(cmd_age, self.config.command_timeout_s) {
                transition = self.damp(SafetyEvent::CommandTimeout(
                    cmd_age,
                    self.config.command_timeout_s,
                ));
            } else if !fresh(state_age, self.config.lowstate_timeout_s) {
                transition = self.damp(SafetyEvent::LowStateStale(
                    state_age,
                    self.config.lowstate_timeout_s,
                ));
            }
        }
        if self.state == BridgeState::Ramp && now_s - self.ramp_start_s >= self.config.ramp_s {
            transition = self.enter(BridgeState::Active, "ramp complete".into());
        }
        let targets = match self.state {
            BridgeState::Passive => None,
            BridgeState::Damping => Some(self.damping_targets()),
            BridgeState::Ramp | BridgeState::Active => match self.clamped_targets(now_s) {
                Ok(t) => Some(t),
                Err(why) => {
                    transition = self.damp(why).or(transition);
                    Some(self.damping_targets())
                }
            },
        };
        if self.state == BridgeState::Active {
            self.check_following(now_s);
        }
        (self.build(targets.as_deref()), transition)
    }

    /// The damping command of one motor: no stiffness, `damping_kd`, the measured position (or 0).
    fn damping_target(&self, motor: usize) -> MotorTarget {
        let q = self
            .measured_q
            .as_ref()
            .and_then(|q| q.get(motor).copied())
            .filter(|q| finite_f32(*q))
            .unwrap_or(0.0);
        MotorTarget {
            q,
            kd: self.config.damping_kd,
            ..ZERO_TARGET
        }
    }

    fn damping_targets(&self) -> Vec<MotorTarget> {
        (0..MOTOR_SLOTS).map(|i| self.damping_target(i)).collect()
    }

    /// The command in force, ramped and clamped to the joint limits, joint speed and gain ranges, or
    /// why it cannot be sent (a field not finite after clamping: the caller damps).
    fn clamped_targets(&mut self, now_s: f64) -> Result<Vec<MotorTarget>, SafetyEvent> {
        let n = self.config.joint_names.len();
        let Some(command) = self.command.as_ref() else {
            return Err(SafetyEvent::NoCommand);
        };
        let alpha = if self.state == BridgeState::Ramp && self.config.ramp_s > 0.0 {
            clamp((now_s - self.ramp_start_s) / self.config.ramp_s, 0.0, 1.0)
        } else {
            1.0
        };
        if now_s > self.last_sent_s {
            self.slew_from_q = self.last_sent_q.clone();
            self.slew_from_s = self.last_sent_s;
        }
        let dt = (now_s - self.slew_from_s).max(0.0);
        let mut clamped_any = false;
        let mut out = Vec::with_capacity(n);
        for (i, (lim, &c)) in self.config.limits.iter().zip(command).enumerate().take(n) {
            let from = self.ramp_from.get(i).copied().unwrap_or(f64::NAN);
            let goal = from + alpha * (c.q - from);
            let mut q = clamp(goal, lim.lower_rad, lim.upper_rad);
            if let Some(prev) = self.slew_from_q.as_ref().and_then(|p| p.get(i)) {
                let step = lim.velocity_rad_s * dt;
                q = clamp(q, prev - step, prev + step);
            }
            let t = MotorTarget {
                q,
                dq: clamp(c.dq, -lim.velocity_rad_s, lim.velocity_rad_s),
                tau: clamp(c.tau, -lim.effort_nm, lim.effort_nm),
                kp: clamp(c.kp, 0.0, lim.kp_max),
                kd: clamp(c.kd, 0.0, lim.kd_max),
            };
            if let Some(field) = t.non_finite_field() {
                return Err(SafetyEvent::NonFiniteOutput {
                    motor: i,
                    joint: self.config.joint_names[i].clone(),
                    field,
                });
            }
            clamped_any |=
                t.q != goal || t.dq != c.dq || t.tau != c.tau || t.kp != c.kp || t.kd != c.kd;
            out.push(t);
        }
        if clamped_any {
            self.counters.commands_clamped += 1;
        }
        self.last_sent_q = Some(out.iter().map(|t| t.q).collect());
        self.last_sent_s = now_s;
        Ok(out)
    }

    fn check_following(&mut self, now_s: f64) {
        let (Some(sent), Some(measured)) = (&self.last_sent_q, &self.measured_q) else {
            return;
        };
        let Some(command) = &self.command else { return };
        let stiff: Vec<usize> = (0..sent.len()).filter(|i| command[*i].kp > 0.0).collect();
        if stiff.is_empty() {
            self.not_following_since_s = None;
            return;
        }
        let off = stiff
            .iter()
            .filter(|i| (sent[**i] - measured[**i]).abs() > self.config.not_following_error_rad)
            .count();
        if 2 * off > stiff.len() {
            let since = *self.not_following_since_s.get_or_insert(now_s);
            self.not_following = now_s - since >= self.config.not_following_s;
        } else {
            self.not_following_since_s = None;
            self.not_following = false;
        }
    }

    /// The sealed LowCmd of `targets` (zero gains where none). Where commands leave: a motor any of
    /// whose fields is not finite as f32 gets the damping command instead (counted); `tick` has
    /// already sent the chain to DAMPING in that case, this is the last guard.
    fn build(&mut self, targets: Option<&[MotorTarget]>) -> LowCmd {
        // A fresh message each time: never reuse a buffer whose padding or stale fields could differ.
        let mut cmd = LowCmd {
            mode_pr: MODE_PR_SERIES,
            mode_machine: self.mode_machine,
            ..Default::default()
        };
        let mut sanitised = 0;
        for (i, m) in cmd.motor_cmd.iter_mut().enumerate() {
            m.mode = MOTOR_MODE_ENABLE;
            if let Some(t) = targets.and_then(|t| t.get(i)) {
                let t = if t.non_finite_field().is_some() {
                    sanitised += 1;
                    let d = self.damping_target(i);
                    if d.non_finite_field().is_some() {
                        ZERO_TARGET
                    } else {
                        d
                    }
                } else {
                    *t
                };
                m.q = t.q as f32;
                m.dq = t.dq as f32;
                m.tau = t.tau as f32;
                m.kp = t.kp as f32;
                m.kd = t.kd as f32;
            }
        }
        self.counters.lowcmd_sanitised += sanitised;
        cmd.seal();
        cmd
    }
}

impl MotorTarget {
    /// The first field that is not finite, or too large for LowCmd's f32.
    fn non_finite_field(&self) -> Option<&'static str> {
        [
            ("q", self.q),
            ("dq", self.dq),
            ("tau", self.tau),
            ("kp", self.kp),
            ("kd", self.kd),
        ]
        .into_iter()
        .find(|(_, v)| !finite_f32(*v))
        .map(|(f, _)| f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 3;

    fn config() -> SafetyConfig {
        SafetyConfig {
            joint_names: (0..N).map(|i| format!("j{i}")).collect(),
            limits: vec![
                MotorLimits {
                    lower_rad: -1.0,
                    upper_rad: 1.0,
                    velocity_rad_s: 10.0,
                    effort_nm: 20.0,
                    kp_max: 200.0,
                    kd_max: 10.0
                };
                N
            ],
            ramp_s: 1.0,
            command_timeout_s: 0.1,
            lowstate_timeout_s: 0.1,
            damping_kd: 8.0,
            arm_command_max_age_s: 0.5,
            not_following_error_rad: 0.2,
            not_following_s: 1.0,
            damping_buttons: Remote::BUTTON_SELECT,
            estop_heartbeat_timeout_s: 0.0,
        }
    }

    fn lowstate(q: f32) -> LowState {
        let mut s = LowState {
            mode_machine: 5,
            ..Default::default()
        };
        for m in s.motor_state.iter_mut() {
            m.q = q;
        }
        s.seal();
        s
    }

    fn command(q: f64, kp: f64) -> JointCommand {
        JointCommand {
            name: (0..N).map(|i| format!("j{i}")).collect(),
            position: vec![q; N],
            velocity: vec![],
            effort: vec![],
            kp: vec![kp; N],
            kd: vec![1.0; N],
            ..Default::default()
        }
    }

    /// A chain that is ACTIVE at t = 2 s with the robot at 0.5 rad and a command of 0.5 rad.
    fn active() -> SafetyChain {
        let mut c = SafetyChain::new(config());
        c.on_lowstate(0.0, &lowstate(0.0)).unwrap();
        c.on_command(0.0, &command(0.5, 40.0)).unwrap();
        c.arm(0.0, true).unwrap();
        let mut t = 0.0;
        while t < 1.2 {
            t += 0.02;
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            c.on_command(t, &command(0.5, 40.0)).unwrap();
            c.tick(t);
        }
        assert_eq!(c.state(), BridgeState::Active);
        c
    }

    #[test]
    fn passive_streams_zero_gains_with_mode_machine_and_crc() {
        let mut c = SafetyChain::new(config());
        c.on_lowstate(0.0, &lowstate(0.3)).unwrap();
        let (cmd, t) = c.tick(0.01);
        assert!(t.is_none());
        assert_eq!(c.state(), BridgeState::Passive);
        assert!(cmd.crc_is_valid());
        assert_eq!(cmd.mode_machine, 5);
        assert!(cmd
            .motor_cmd
            .iter()
            .all(|m| m.kp == 0.0 && m.kd == 0.0 && m.mode == 1));
    }

    #[test]
    fn arming_needs_state_and_a_fresh_command_then_ramps() {
        let mut c = SafetyChain::new(config());
        assert!(matches!(c.arm(0.0, true), Err(Rejection::ArmRefused(_))));
        c.on_lowstate(0.0, &lowstate(0.0)).unwrap();
        assert!(
            matches!(c.arm(0.0, true), Err(Rejection::ArmRefused(m)) if m.contains("joint_command"))
        );
        c.on_command(0.0, &command(0.5, 40.0)).unwrap();
        let t = c.arm(0.0, true).unwrap().unwrap();
        assert_eq!((t.from, t.to), (BridgeState::Passive, BridgeState::Ramp));
        c.on_lowstate(0.5, &lowstate(0.25)).unwrap();
        c.on_command(0.5, &command(0.5, 40.0)).unwrap();
        let (cmd, _) = c.tick(0.5);
        // Half way through the ramp: half way from the measured 0 to the commanded 0.5.
        assert!((cmd.motor_cmd[0].q - 0.25).abs() < 1e-6);
        assert_eq!(cmd.motor_cmd[0].kp, 40.0);
        assert_eq!(active().state(), BridgeState::Active);
    }

    #[test]
    fn commands_are_clamped_to_limits_speed_and_gains() {
        let mut c = active();
        c.on_command(1.22, &command(5.0, 1e4)).unwrap();
        c.on_lowstate(1.22, &lowstate(0.5)).unwrap();
        let (cmd, _) = c.tick(1.22);
        // The limit is 1 rad, but the speed clamp allows 10 rad/s · 0.02 s from 0.5 first.
        assert!(
            (cmd.motor_cmd[0].q - 0.7).abs() < 1e-6,
            "{}",
            cmd.motor_cmd[0].q
        );
        assert_eq!(cmd.motor_cmd[0].kp, 200.0);
        for k in 1..20 {
            let t = 1.22 + 0.02 * k as f64;
            c.on_command(t, &command(5.0, 40.0)).unwrap();
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            let (cmd, _) = c.tick(t);
            assert!(cmd.motor_cmd[0].q <= 1.0);
        }
        assert!(c.counters.commands_clamped > 0);
    }

    #[test]
    fn the_last_lowcmd_of_an_instant_does_not_depend_on_whether_a_tick_came_first() {
        // The controller's command and the bridge's own tick at the same (simulated) time: the
        // LowCmd sent last at that instant is the same whichever of the two came first.
        let (mut tick_first, mut command_first) = (active(), active());
        tick_first.tick(1.22);
        tick_first.on_command(1.22, &command(0.9, 40.0)).unwrap();
        let (after_tick, _) = tick_first.tick(1.22);
        command_first.on_command(1.22, &command(0.9, 40.0)).unwrap();
        command_first.tick(1.22);
        let (after_command, _) = command_first.tick(1.22);
        assert_eq!(after_tick.motor_cmd[0].q, after_command.motor_cmd[0].q);
        // And the speed clamp still holds between instants: 10 rad/s for 0.02 s from 0.5.
        assert!(
            (after_tick.motor_cmd[0].q - 0.7).abs() < 1e-6,
            "{}",
            after_tick.motor_cmd[0].q
        );
    }

    #[test]
    fn with_the_estop_heartbeat_a_silent_estop_refuses_arming_and_damps() {
        let mut config = config();
        config.estop_heartbeat_timeout_s = 0.5;
        let mut c = SafetyChain::new(config);
        c.on_lowstate(0.0, &lowstate(0.0)).unwrap();
        c.on_command(0.0, &command(0.5, 40.0)).unwrap();
        // No estop message yet: arming is refused, naming the heartbeat.
        let refused = c.arm(0.0, true).unwrap_err().to_string();
        assert!(refused.contains("estop heartbeat"), "{refused}");
        // The operator's estop publishes false at 5 Hz: armed, and ACTIVE while it keeps coming.
        c.on_estop(0.0, false);
        c.arm(0.0, true).unwrap();
        let mut t: f64 = 0.0;
        while t < 2.0 {
            t += 0.02;
            if (t * 50.0).round() as i64 % 10 == 0 {
                c.on_estop(t, false);
            }
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            c.on_command(t, &command(0.5, 40.0)).unwrap();
            c.tick(t);
        }
        assert_eq!(c.state(), BridgeState::Active);
        // The link to the operator is lost: commands and state still flow, the estop falls silent.
        let last_estop = t;
        while t < last_estop + 0.52 {
            t += 0.02;
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            c.on_command(t, &command(0.5, 40.0)).unwrap();
            c.tick(t);
        }
        assert_eq!(c.state(), BridgeState::Damping);
        let reason = c.damping_reason().unwrap().to_string();
        assert!(reason.starts_with("no estop heartbeat"), "{reason}");
        // Off (0), the last estop message holds however old it is.
        let mut c = active();
        for k in 1..200 {
            let t = 1.2 + 0.02 * f64::from(k);
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            c.on_command(t, &command(0.5, 40.0)).unwrap();
            c.tick(t);
        }
        assert_eq!(c.state(), BridgeState::Active);
    }

    #[test]
    fn estop_timeout_nan_and_stale_state_all_damp_and_latch() {
        let mut c = active();
        let t = c.on_estop(1.29, true).unwrap();
        assert_eq!(t.to, BridgeState::Damping);
        let (cmd, _) = c.tick(1.3);
        assert!(cmd
            .motor_cmd
            .iter()
            .all(|m| m.kp == 0.0 && m.kd == 8.0 && m.mode == 1));
        assert!(cmd.crc_is_valid());
        // Latched: commands do not leave DAMPING; arming needs the estop released.
        c.on_command(1.3, &command(0.5, 40.0)).unwrap();
        c.tick(1.31);
        assert_eq!(c.state(), BridgeState::Damping);
        assert!(c.arm(1.31, true).is_err());
        c.on_estop(1.31, false);
        c.on_lowstate(1.31, &lowstate(0.5)).unwrap();
        assert_eq!(c.arm(1.31, true).unwrap().unwrap().to, BridgeState::Ramp);

        let mut c = active();
        let (_, t) = c.tick(1.5);
        assert!(
            matches!(c.damping_reason(), Some(SafetyEvent::CommandTimeout(..))),
            "{t:?}"
        );

        let mut c = active();
        let mut bad = command(0.5, 40.0);
        bad.position[1] = f64::NAN;
        assert_eq!(
            c.on_command(1.21, &bad).unwrap().unwrap().to,
            BridgeState::Damping
        );
        assert_eq!(c.counters.commands_rejected, 1);

        let mut c = active();
        c.on_command(1.35, &command(0.5, 40.0)).unwrap();
        c.tick(1.35);
        assert!(matches!(
            c.damping_reason(),
            Some(SafetyEvent::LowStateStale(..))
        ));
    }

    #[test]
    fn a_bad_lowstate_crc_is_rejected_and_counted() {
        let mut c = SafetyChain::new(config());
        let mut s = lowstate(0.1);
        s.crc ^= 1;
        assert!(matches!(
            c.on_lowstate(0.0, &s),
            Err(Rejection::BadLowStateCrc { .. })
        ));
        assert_eq!(c.counters.lowstate_bad_crc, 1);
        assert!(c.arm(0.0, true).is_err());
    }

    #[test]
    fn remote_select_damps() {
        let mut c = active();
        let mut s = lowstate(0.5);
        s.wireless_remote[2] = Remote::BUTTON_SELECT as u8;
        s.seal();
        assert_eq!(
            c.on_lowstate(1.21, &s).unwrap().unwrap().to,
            BridgeState::Damping
        );
    }

    #[test]
    fn a_robot_that_ignores_commands_is_reported() {
        let mut c = active();
        let mut t = 1.2;
        while t < 2.5 {
            t += 0.02;
            // The command moves to 0.9 rad, the robot stays at 0.5 (not in debug mode).
            c.on_command(t, &command(0.9, 40.0)).unwrap();
            c.on_lowstate(t, &lowstate(0.5)).unwrap();
            c.tick(t);
        }
        assert!(c.not_following());
        assert_eq!(c.state(), BridgeState::Active);
    }

    #[test]
    fn malformed_commands_are_rejected() {
        let mut c = active();
        let mut wrong = command(0.5, 40.0);
        wrong.kp.pop();
        assert!(
            matches!(c.on_command(1.21, &wrong), Err(Rejection::BadCommand(m)) if m.contains("kp"))
        );
        let mut unknown = command(0.5, 40.0);
        unknown.name[0] = "elbow".into();
        assert!(
            matches!(c.on_command(1.21, &unknown), Err(Rejection::BadCommand(m)) if m.contains("elbow"))
        );
        assert_eq!(c.state(), BridgeState::Active);
    }

    /// One named change to a value, for the table-driven tests.
    type Mutation<T> = fn(&mut T);

    fn lowstate_with(f: impl FnOnce(&mut LowState)) -> LowState {
        let mut s = lowstate(0.5);
        f(&mut s);
        s.seal();
        s
    }

    fn assert_all_finite(cmd: &LowCmd) {
        assert!(cmd.crc_is_valid());
        for (i, m) in cmd.motor_cmd.iter().enumerate() {
            for v in [m.q, m.dq, m.tau, m.kp, m.kd] {
                assert!(v.is_finite(), "motor {i}: {m:?}");
            }
        }
    }

    #[test]
    fn a_nan_q_lowstate_is_rejected_counted_and_refuses_arming() {
        let mut c = SafetyChain::new(config());
        c.on_command(0.0, &command(0.5, 40.0)).unwrap();
        let bad = lowstate_with(|s| s.motor_state[1].q = f32::NAN);
        assert!(
            matches!(c.on_lowstate(0.0, &bad), Err(Rejection::NonFiniteLowState(m)) if m.contains("motor 1") && m.contains(" q "))
        );
        assert_eq!(c.counters.lowstate_non_finite, 1);
        assert_eq!(c.counters.lowstate_bad_crc, 0);
        assert!(c.measured_q.is_none(), "not stored");
        let refused = c.arm(0.0, true).unwrap_err().to_string();
        assert!(
            refused.contains("rejected")
                && refused.contains("non-finite")
                && refused.contains("no valid"),
            "{refused}"
        );
        // A valid one after a valid one and a NaN one: the latest decides.
        c.on_lowstate(0.01, &lowstate(0.5)).unwrap();
        c.on_lowstate(0.02, &bad).unwrap_err();
        assert!(c
            .arm(0.02, true)
            .unwrap_err()
            .to_string()
            .contains("rejected"));
        c.on_lowstate(0.03, &lowstate(0.5)).unwrap();
        assert_eq!(c.arm(0.03, true).unwrap().unwrap().to, BridgeState::Ramp);
        let (cmd, _) = c.tick(0.04);
        assert_all_finite(&cmd);
    }

    #[test]
    fn an_inf_q_lowstate_while_active_is_never_used_and_goes_stale_to_damping() {
        for v in [f32::INFINITY, f32::NEG_INFINITY] {
            let mut c = active();
            let bad = lowstate_with(|s| s.motor_state[0].q = v);
            let mut t = 1.2;
            while t < 1.5 {
                t += 0.02;
                assert!(c.on_lowstate(t, &bad).is_err());
                c.on_command(t, &command(0.5, 40.0)).unwrap();
                let (cmd, _) = c.tick(t);
                assert_all_finite(&cmd);
                // Until the watchdog fires, the chain keeps the last valid state (0.5 rad).
                assert!(
                    (cmd.motor_cmd[0].q - 0.5).abs() < 1e-6,
                    "{:?}",
                    cmd.motor_cmd[0]
                );
            }
            assert_eq!(c.state(), BridgeState::Damping);
            assert!(matches!(
                c.damping_reason(),
                Some(SafetyEvent::LowStateStale(..))
            ));
            assert!(c.counters.lowstate_non_finite >= 10);
            assert!(c
                .arm(t, true)
                .unwrap_err()
                .to_string()
                .contains("non-finite"));
        }
    }

    #[test]
    fn non_finite_dq_tau_and_imu_lowstates_are_rejected() {
        let cases: Vec<(&str, Mutation<LowState>)> = vec![
            ("dq", |s| s.motor_state[2].dq = f32::NAN),
            ("tau_est", |s| s.motor_state[0].tau_est = f32::INFINITY),
            ("quaternion", |s| s.imu_state.quaternion[3] = f32::NAN),
            ("gyroscope", |s| {
                s.imu_state.gyroscope[1] = f32::NEG_INFINITY
            }),
            ("accelerometer", |s| s.imu_state.accelerometer[0] = f32::NAN),
        ];
        for (field, f) in cases {
            let mut c = SafetyChain::new(config());
            let bad = lowstate_with(f);
            let err = c.on_lowstate(0.0, &bad).unwrap_err().to_string();
            assert!(err.contains(field) && err.contains("non-finite"), "{err}");
            assert_eq!(c.counters.lowstate_non_finite, 1);
        }
        // Motors beyond the motor map (slots the G1 29-DoF does not use) are not looked at.
        let mut c = SafetyChain::new(config());
        c.on_lowstate(0.0, &lowstate_with(|s| s.motor_state[N].q = f32::NAN))
            .unwrap();
    }

    #[test]
    fn an_implausible_joint_position_is_rejected() {
        let mut c = SafetyChain::new(config());
        let far = lowstate_with(|s| s.motor_state[0].q = 1e30);
        assert!(matches!(
            c.on_lowstate(0.0, &far),
            Err(Rejection::LowStateOutOfRange(_))
        ));
        assert_eq!(c.counters.lowstate_out_of_range, 1);
        // Slightly outside the limits (within the margin) is a real robot's state.
        c.on_lowstate(0.0, &lowstate_with(|s| s.motor_state[0].q = 1.2))
            .unwrap();
    }

    #[test]
    fn every_non_finite_command_field_damps() {
        for field in ["position", "velocity", "effort", "kp", "kd"] {
            let mut c = active();
            let mut bad = command(0.5, 40.0);
            let v = match field {
                "position" => &mut bad.position,
                "velocity" => {
                    bad.velocity = vec![0.0; N];
                    &mut bad.velocity
                }
                "effort" => {
                    bad.effort = vec![0.0; N];
                    &mut bad.effort
                }
                "kp" => &mut bad.kp,
                _ => &mut bad.kd,
            };
            v[2] = f64::INFINITY;
            c.on_command(1.21, &bad).unwrap().unwrap();
            assert_eq!(
                c.damping_reason(),
                Some(&SafetyEvent::NonFiniteCommand(field))
            );
            let (cmd, _) = c.tick(1.22);
            assert_all_finite(&cmd);
        }
    }

    #[test]
    fn clamp_never_panics() {
        assert_eq!(clamp(2.0, -1.0, 1.0), 1.0);
        assert!(clamp(0.0, 1.0, -1.0).is_nan());
        assert!(clamp(0.0, f64::NAN, 1.0).is_nan());
        assert!(clamp(0.0, -1.0, f64::NAN).is_nan());
        assert!(clamp(f64::NAN, -1.0, 1.0).is_nan());
        assert_eq!(clamp(0.5, f64::NEG_INFINITY, f64::INFINITY), 0.5);
    }

    #[test]
    fn bad_limits_and_parameters_are_refused_at_config_naming_them() {
        let cases: Vec<(&str, Mutation<SafetyConfig>)> = vec![
            ("j1: lower limit 2 is above upper limit 1", |c| {
                c.limits[1].lower_rad = 2.0
            }),
            ("j0: lower limit NaN", |c| c.limits[0].lower_rad = f64::NAN),
            ("j2: upper limit inf", |c| {
                c.limits[2].upper_rad = f64::INFINITY
            }),
            ("j0: velocity limit inf", |c| {
                c.limits[0].velocity_rad_s = f64::INFINITY
            }),
            ("j0: velocity limit is 0", |c| {
                c.limits[0].velocity_rad_s = 0.0
            }),
            ("j1: effort limit -1 is negative", |c| {
                c.limits[1].effort_nm = -1.0
            }),
            ("j1: kp_max NaN", |c| c.limits[1].kp_max = f64::NAN),
            ("j2: kd_max 1e300 is too large", |c| {
                c.limits[2].kd_max = 1e300
            }),
            ("damping_kd NaN must be a finite non-negative number", |c| {
                c.damping_kd = f64::NAN
            }),
            (
                "command_timeout_s 0e0 must be a finite positive number",
                |c| c.command_timeout_s = 0.0,
            ),
            ("joint j0 appears twice", |c| c.joint_names[1] = "j0".into()),
            ("2 joint names but 3 joint limits", |c| {
                c.joint_names.pop();
            }),
        ];
        for (expected, f) in cases {
            let mut cfg = config();
            f(&mut cfg);
            let err = SafetyChain::try_new(cfg.clone())
                .err()
                .expect(expected)
                .to_string();
            assert!(err.contains(expected), "{err} (expected {expected})");
            assert!(!err.contains('\n'));
            assert!(cfg.validate().is_err());
        }
        assert!(config().validate().is_ok());
    }

    const A: WriterId = WriterId([1; 16]);
    const B: WriterId = WriterId([2; 16]);

    #[test]
    fn a_second_joint_command_writer_while_active_damps() {
        let mut c = SafetyChain::new(config());
        c.on_lowstate(0.0, &lowstate(0.0)).unwrap();
        c.on_command_from(0.0, &command(0.5, 40.0), Some(A))
            .unwrap();
        c.arm(0.0, true).unwrap();
        for k in 1..5 {
            let t = 0.02 * k as f64;
            c.on_lowstate(t, &lowstate(0.0)).unwrap();
            c.on_command_from(t, &command(0.5, 40.0), Some(A)).unwrap();
            c.tick(t);
        }
        assert_eq!(c.state(), BridgeState::Ramp);
        let tr = c
            .on_command_from(0.1, &command(-0.5, 40.0), Some(B))
            .unwrap()
            .unwrap();
        assert_eq!(tr.to, BridgeState::Damping);
        assert_eq!(tr.reason, format!("a second joint_command writer ({B})"));
        assert!(
            tr.reason.contains("0202020202020202020202.02020202"),
            "{}",
            tr.reason
        );
        assert_eq!(c.counters.commands_second_writer, 1);
        // Both keep writing: re-arming is refused while two writers are live.
        c.on_command_from(0.12, &command(0.5, 40.0), Some(A))
            .unwrap();
        c.on_lowstate(0.12, &lowstate(0.0)).unwrap();
        let refused = c.arm(0.12, true).unwrap_err().to_string();
        assert!(refused.contains("two joint_command writers"), "{refused}");
        // The second one stops: after arm_command_max_age_s, A alone may arm again.
        c.on_command_from(0.8, &command(0.5, 40.0), Some(A))
            .unwrap();
        c.on_lowstate(0.8, &lowstate(0.0)).unwrap();
        assert_eq!(c.arm(0.8, true).unwrap().unwrap().to, BridgeState::Ramp);
    }

    #[test]
    fn a_controller_restarted_while_passive_may_arm() {
        let mut c = SafetyChain::new(config());
        c.on_lowstate(0.0, &lowstate(0.0)).unwrap();
        c.on_command_from(0.0, &command(0.5, 40.0), Some(A))
            .unwrap();
        c.on_command_from(1.0, &command(0.5, 40.0), Some(B))
            .unwrap();
        c.on_lowstate(1.0, &lowstate(0.0)).unwrap();
        assert_eq!(c.arm(1.0, true).unwrap().unwrap().to, BridgeState::Ramp);
        assert!(c
            .on_command_from(1.02, &command(0.5, 40.0), Some(B))
            .unwrap()
            .is_none());
    }

    #[test]
    fn a_non_finite_output_damps_and_the_lowcmd_stays_finite() {
        let mut c = active();
        c.on_command(1.22, &command(0.5, 40.0)).unwrap();
        c.on_lowstate(1.22, &lowstate(0.5)).unwrap();
        // What no input can produce any more: a NaN in the chain's own state.
        c.last_sent_q = Some(vec![f64::NAN; N]);
        let (cmd, tr) = c.tick(1.22);
        assert_eq!(tr.unwrap().to, BridgeState::Damping);
        assert!(matches!(
            c.damping_reason(),
            Some(SafetyEvent::NonFiniteOutput {
                motor: 0,
                field: "q",
                ..
            })
        ));
        assert_all_finite(&cmd);
        assert!(cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd == 8.0));
        // And build itself replaces a non-finite motor command by the damping one.
        let mut t = vec![
            MotorTarget {
                kp: 40.0,
                ..ZERO_TARGET
            };
            N
        ];
        t[1].q = f64::NAN;
        t[2].tau = 1e300;
        let cmd = c.build(Some(&t));
        assert_all_finite(&cmd);
        assert_eq!((cmd.motor_cmd[1].kp, cmd.motor_cmd[1].kd), (0.0, 8.0));
        assert_eq!((cmd.motor_cmd[2].kp, cmd.motor_cmd[2].tau), (0.0, 0.0));
        assert_eq!(cmd.motor_cmd[0].kp, 40.0);
        assert_eq!(c.counters.lowcmd_sanitised, 2);
    }

    /// xorshift64*: a seeded generator, so that a failure is reproducible.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
        /// Mostly plausible values; with probability 6/`bad_in`, huge, -0 or not finite.
        fn value(&mut self, scale: f64, bad_in: u64) -> f64 {
            match self.below(bad_in) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                2 => f64::NEG_INFINITY,
                3 => 1e300 * (self.unit() - 0.5),
                4 => f64::MAX,
                5 => -0.0,
                _ => scale * (2.0 * self.unit() - 1.0),
            }
        }
    }

    #[test]
    fn tick_never_emits_a_non_finite_value_for_random_inputs() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let lim = config().limits[0];
        let mut visited = std::collections::HashSet::new();
        for run in 0..60u64 {
            let mut c = SafetyChain::new(SafetyConfig {
                ramp_s: 0.2,
                ..config()
            });
            // Runs with rare faults reach ACTIVE; runs with frequent ones hammer every path.
            let bad_in = [40, 400, 20_000][(run % 3) as usize];
            let mut t = 0.0;
            for _step in 0..2000 {
                t += 0.01 * rng.unit();
                match rng.below(10) {
                    0..=2 => {
                        let mut s = lowstate(0.0);
                        for m in s.motor_state[..N].iter_mut() {
                            m.q = rng.value(1.2, bad_in) as f32;
                            m.dq = rng.value(5.0, bad_in) as f32;
                            m.tau_est = rng.value(5.0, bad_in) as f32;
                        }
                        s.imu_state.quaternion[0] = rng.value(1.0, bad_in) as f32;
                        s.seal();
                        if rng.below(bad_in.min(50)) == 0 {
                            s.crc ^= 1;
                        }
                        let _ = c.on_lowstate(t, &s);
                    }
                    3..=5 => {
                        let mut cmd = command(0.0, 0.0);
                        for k in 0..N {
                            cmd.position[k] = rng.value(2.0, bad_in);
                            cmd.kp[k] = rng.value(300.0, bad_in).abs();
                            cmd.kd[k] = rng.value(20.0, bad_in).abs();
                        }
                        if rng.below(2) == 0 {
                            cmd.velocity = (0..N).map(|_| rng.value(20.0, bad_in)).collect();
                            cmd.effort = (0..N).map(|_| rng.value(40.0, bad_in)).collect();
                        }
                        let writer = match rng.below(bad_in.min(300)) {
                            0 => Some(B),
                            1 => None,
                            _ => Some(A),
                        };
                        let _ = c.on_command_from(t, &cmd, writer);
                    }
                    6 => {
                        let _ = c.arm(t, rng.below(bad_in.min(100)) != 0);
                    }
                    7 => {
                        c.on_estop(t, rng.below(bad_in.min(100)) == 0);
                    }
                    _ => {}
                }
                let (cmd, _) = c.tick(t);
                assert_all_finite(&cmd);
                visited.insert(c.state());
                for m in &cmd.motor_cmd[..N] {
                    assert!(m.kp >= 0.0 && m.kp as f64 <= lim.kp_max);
                    assert!(m.kd >= 0.0 && m.kd as f64 <= lim.kd_max.max(8.0));
                    assert!((m.tau as f64).abs() <= lim.effort_nm);
                    assert!((m.dq as f64).abs() <= lim.velocity_rad_s);
                }
                match c.state() {
                    BridgeState::Passive => {
                        assert!(cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd == 0.0))
                    }
                    BridgeState::Damping => {
                        assert!(cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd == 8.0));
                        assert!(c.damping_reason().is_some());
                    }
                    BridgeState::Ramp | BridgeState::Active => {}
                }
            }
        }
        // The walk went through every state, so the assertions covered RAMP and ACTIVE too.
        assert_eq!(visited.len(), 4, "{visited:?}");
    }
}
