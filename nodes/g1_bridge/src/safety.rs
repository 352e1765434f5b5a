//! The safety chain between the controller and the motors (DESIGN.md, "Safety chain").
//!
//! ```text
//!  PASSIVE ──arm──► RAMP ──ramp_s elapsed──► ACTIVE
//!     ▲               │                        │
//!     └──disarm───────┴──────► DAMPING ◄───────┘   on estop, command timeout, stale/bad LowState,
//!                                 │                 non-finite command, remote damping button
//!                                 └──arm──► RAMP    (latched until re-armed)
//! ```
//!
//! Every LowCmd leaves [`SafetyChain::tick`] freshly built and sealed (CRC over a zero-padded packed
//! buffer), with `mode` 1 on the body motors and LowState's `mode_machine` echoed.

use msgs::head_msgs::msg::JointCommand;
use msgs::unitree::{Remote, MOTOR_SLOTS};
use msgs::unitree_hg::msg::{LowCmd, LowState};

/// `motor_cmd[i].mode` that enables a motor (Unitree hg).
pub const MOTOR_MODE_ENABLE: u8 = 1;
/// `mode_pr` for series (pitch/roll) control of the ankles and waist, as the deployment sets it.
pub const MODE_PR_SERIES: u8 = 0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
}

/// Why something was refused or why the chain went to DAMPING.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyEvent {
    #[error("estop")]
    Estop,
    #[error("no joint_command for {0:.3} s (timeout {1:.3} s)")]
    CommandTimeout(f64, f64),
    #[error("no valid rt/lowstate for {0:.3} s (timeout {1:.3} s)")]
    LowStateStale(f64, f64),
    #[error("non-finite value in joint_command field {0}")]
    NonFiniteCommand(&'static str),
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
    mode_machine: u8,
    measured_q: Option<Vec<f64>>,
    last_lowstate_s: Option<f64>,
    command: Option<Vec<MotorTarget>>,
    last_command_s: Option<f64>,
    ramp_from: Vec<f64>,
    ramp_start_s: f64,
    /// The last position sent per motor and when, for the joint-speed clamp.
    last_sent_q: Option<Vec<f64>>,
    last_sent_s: f64,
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
    pub fn new(config: SafetyConfig) -> Self {
        assert_eq!(
            config.joint_names.len(),
            config.limits.len(),
            "one limit per joint"
        );
        assert!(config.joint_names.len() <= MOTOR_SLOTS);
        SafetyChain {
            config,
            state: BridgeState::Passive,
            damping_reason: None,
            estop: false,
            mode_machine: 0,
            measured_q: None,
            last_lowstate_s: None,
            command: None,
            last_command_s: None,
            ramp_from: Vec::new(),
            ramp_start_s: 0.0,
            last_sent_q: None,
            last_sent_s: 0.0,
            not_following_since_s: None,
            not_following: false,
            counters: SafetyCounters::default(),
        }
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

    /// A LowState from the robot. A bad CRC is rejected (and counted); the robot's state is kept otherwise.
    pub fn on_lowstate(
        &mut self,
        now_s: f64,
        state: &LowState,
    ) -> Result<Option<Transition>, Rejection> {
        let computed = state.compute_crc();
        if computed != state.crc {
            self.counters.lowstate_bad_crc += 1;
            return Err(Rejection::BadLowStateCrc {
                got: state.crc,
                computed,
            });
        }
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

    /// A `joint_command`. Joints are matched by name; names not in the motor map are an error, joints
    /// the command leaves out keep their previous target (or hold the measured position). A non-finite
    /// value sends the chain to DAMPING.
    pub fn on_command(
        &mut self,
        now_s: f64,
        cmd: &JointCommand,
    ) -> Result<Option<Transition>, Rejection> {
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

    pub fn on_estop(&mut self, active: bool) -> Option<Transition> {
        self.estop = active;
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
        let Some(q) = self.measured_q.clone() else {
            return Err(Rejection::ArmRefused(
                "no valid rt/lowstate received yet".into(),
            ));
        };
        if self.lowstate_age(now_s) > self.config.lowstate_timeout_s {
            return Err(Rejection::ArmRefused(format!(
                "rt/lowstate is {:.3} s old",
                self.lowstate_age(now_s)
            )));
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

    fn lowstate_age(&self, now_s: f64) -> f64 {
        self.last_lowstate_s
            .map(|t| now_s - t)
            .unwrap_or(f64::INFINITY)
    }

    /// Runs the watchdogs and builds the LowCmd to send now.
    pub fn tick(&mut self, now_s: f64) -> (LowCmd, Option<Transition>) {
        let mut transition = None;
        if matches!(self.state, BridgeState::Ramp | BridgeState::Active) {
            let cmd_age = self
                .last_command_s
                .map(|t| now_s - t)
                .unwrap_or(f64::INFINITY);
            let state_age = self.lowstate_age(now_s);
            if self.estop {
                transition = self.damp(SafetyEvent::Estop);
            } else if cmd_age > self.config.command_timeout_s {
                transition = self.damp(SafetyEvent::CommandTimeout(
                    cmd_age,
                    self.config.command_timeout_s,
                ));
            } else if state_age > self.config.lowstate_timeout_s {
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
            BridgeState::Damping => {
                let kd = self.config.damping_kd;
                Some(vec![MotorTarget { kd, ..ZERO_TARGET }; MOTOR_SLOTS])
            }
            BridgeState::Ramp | BridgeState::Active => Some(self.clamped_targets(now_s)),
        };
        if self.state == BridgeState::Active {
            self.check_following(now_s);
        }
        (self.build(targets.as_deref()), transition)
    }

    /// The command in force, ramped and clamped to the joint limits, joint speed and gain ranges.
    fn clamped_targets(&mut self, now_s: f64) -> Vec<MotorTarget> {
        let n = self.config.joint_names.len();
        let command = self
            .command
            .clone()
            .expect("RAMP/ACTIVE needs a command (arm checks it)");
        let alpha = if self.state == BridgeState::Ramp && self.config.ramp_s > 0.0 {
            ((now_s - self.ramp_start_s) / self.config.ramp_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let dt = (now_s - self.last_sent_s).max(0.0);
        let mut clamped_any = false;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let lim = &self.config.limits[i];
            let c = command[i];
            let goal = self.ramp_from[i] + alpha * (c.q - self.ramp_from[i]);
            let mut q = goal.clamp(lim.lower_rad, lim.upper_rad);
            if let Some(prev) = &self.last_sent_q {
                let step = lim.velocity_rad_s * dt;
                q = q.clamp(prev[i] - step, prev[i] + step);
            }
            let t = MotorTarget {
                q,
                dq: c.dq.clamp(-lim.velocity_rad_s, lim.velocity_rad_s),
                tau: c.tau.clamp(-lim.effort_nm, lim.effort_nm),
                kp: c.kp.clamp(0.0, lim.kp_max),
                kd: c.kd.clamp(0.0, lim.kd_max),
            };
            clamped_any |=
                t.q != goal || t.dq != c.dq || t.tau != c.tau || t.kp != c.kp || t.kd != c.kd;
            out.push(t);
        }
        if clamped_any {
            self.counters.commands_clamped += 1;
        }
        self.last_sent_q = Some(out.iter().map(|t| t.q).collect());
        self.last_sent_s = now_s;
        out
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

    fn build(&self, targets: Option<&[MotorTarget]>) -> LowCmd {
        // A fresh message each time: never reuse a buffer whose padding or stale fields could differ.
        let mut cmd = LowCmd {
            mode_pr: MODE_PR_SERIES,
            mode_machine: self.mode_machine,
            ..Default::default()
        };
        for (i, m) in cmd.motor_cmd.iter_mut().enumerate() {
            m.mode = MOTOR_MODE_ENABLE;
            if let Some(t) = targets.and_then(|t| t.get(i)) {
                m.q = t.q as f32;
                m.dq = t.dq as f32;
                m.tau = t.tau as f32;
                m.kp = t.kp as f32;
                m.kd = t.kd as f32;
            }
        }
        cmd.seal();
        cmd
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
    fn estop_timeout_nan_and_stale_state_all_damp_and_latch() {
        let mut c = active();
        let t = c.on_estop(true).unwrap();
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
        c.on_estop(false);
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
}
