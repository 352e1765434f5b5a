//! The three hand-eye targets as rigid transforms, their wire form, interpolation, and the mux
//! that picks the one source forwarded to `wbc/targets`.

use msgs::geometry_msgs::msg::{Point, Pose, Quaternion};
use msgs::head_msgs::msg::HandEyeTargets;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use node_runtime::drops::{check_pose, Invalid};

/// A producer of targets, in the mux's priority order (teleop above all).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Source {
    Navigation,
    Reaching,
    Teleop,
}

impl Source {
    pub const ALL: [Source; 3] = [Source::Navigation, Source::Reaching, Source::Teleop];

    /// The `HandEyeTargets.source` value of this producer.
    pub fn wire(self) -> u8 {
        match self {
            Source::Navigation => HandEyeTargets::SOURCE_NAVIGATION,
            Source::Reaching => HandEyeTargets::SOURCE_REACHING,
            Source::Teleop => HandEyeTargets::SOURCE_TELEOP,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Source::Navigation => "navigation",
            Source::Reaching => "reaching",
            Source::Teleop => "teleop",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// What one `wbc/targets` message carries: the forwarded source, or a hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Forwarded {
    Source(Source),
    Hold,
}

impl Forwarded {
    pub fn wire(self) -> u8 {
        match self {
            Forwarded::Source(s) => s.wire(),
            Forwarded::Hold => HandEyeTargets::SOURCE_HOLD,
        }
    }
}

/// Head, left hand and right hand target poses (in the world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    pub head: Isometry3<f64>,
    pub left_hand: Isometry3<f64>,
    pub right_hand: Isometry3<f64>,
}

pub fn pose_to_isometry(p: &Pose) -> Isometry3<f64> {
    let q = &p.orientation;
    Isometry3::from_parts(
        Translation3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

pub fn isometry_to_pose(t: &Isometry3<f64>) -> Pose {
    let q = t.rotation.quaternion();
    Pose {
        position: Point {
            x: t.translation.x,
            y: t.translation.y,
            z: t.translation.z,
        },
        orientation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

/// Interpolation of two poses: straight line for the position, slerp for the orientation.
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, alpha: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, alpha);
    // `try_slerp` fails only for opposite rotations; then any path is as good: take b's.
    let r = a
        .rotation
        .try_slerp(&b.rotation, alpha, 1e-9)
        .unwrap_or(if alpha < 0.5 { a.rotation } else { b.rotation });
    Isometry3::from_parts(Translation3::from(t), r)
}

/// Smooth step 3s² − 2s³ on [0, 1]: zero velocity at both ends of a blend.
pub fn smoothstep(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

impl Targets {
    /// From a message, checked: finite positions, unit quaternions.
    pub fn from_message(m: &HandEyeTargets) -> Result<Self, Invalid> {
        check_pose("head", &m.head)?;
        check_pose("left_hand", &m.left_hand)?;
        check_pose("right_hand", &m.right_hand)?;
        Ok(Targets {
            head: pose_to_isometry(&m.head),
            left_hand: pose_to_isometry(&m.left_hand),
            right_hand: pose_to_isometry(&m.right_hand),
        })
    }

    pub fn interpolate(&self, to: &Targets, alpha: f64) -> Targets {
        Targets {
            head: interpolate(&self.head, &to.head, alpha),
            left_hand: interpolate(&self.left_hand, &to.left_hand, alpha),
            right_hand: interpolate(&self.right_hand, &to.right_hand, alpha),
        }
    }

    pub fn head_position(&self) -> Vector3<f64> {
        self.head.translation.vector
    }
}

/// A received sample of one source, with its receive time on the node clock.
#[derive(Debug, Clone, Copy)]
struct Sample {
    targets: Targets,
    received_s: f64,
}

/// Settings of the mux.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuxParams {
    pub source_timeout_s: f64,
    pub teleop_timeout_s: f64,
    pub handover_s: f64,
    pub max_head_step_m: f64,
}

/// One output of the mux.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuxOutput {
    pub targets: Targets,
    pub forwarded: Forwarded,
}

/// A blend from the targets published last to a newly forwarded source.
#[derive(Debug, Clone, Copy)]
struct Blend {
    from: Targets,
    start_s: f64,
}

/// Forwards exactly one source: teleop while fresh, else the source the phase asks for while
/// fresh, else a hold of the last output (nothing before the first output). Whenever the
/// forwarded source changes the output blends from the last output to the new source over
/// `handover_s`; a guard limits every head step to `max_head_step_m` and counts the clamps.
#[derive(Debug, Clone)]
pub struct Mux {
    params: MuxParams,
    samples: [Option<Sample>; 3],
    last: Option<MuxOutput>,
    blend: Option<Blend>,
    head_steps_clamped: u64,
    forwarded_counts: [u64; 4],
}

impl Mux {
    pub fn new(params: MuxParams) -> Self {
        Mux {
            params,
            samples: [None; 3],
            last: None,
            blend: None,
            head_steps_clamped: 0,
            forwarded_counts: [0; 4],
        }
    }

    pub fn on_sample(&mut self, source: Source, targets: Targets, now_s: f64) {
        self.samples[source.index()] = Some(Sample {
            targets,
            received_s: now_s,
        });
    }

    /// The newest sample of `source` when it is fresh (received within its timeout).
    pub fn fresh(&self, source: Source, now_s: f64) -> Option<(Targets, f64)> {
        let timeout_s = match source {
            Source::Teleop => self.params.teleop_timeout_s,
            _ => self.params.source_timeout_s,
        };
        self.samples[source.index()]
            .filter(|s| now_s - s.received_s <= timeout_s)
            .map(|s| (s.targets, s.received_s))
    }

    /// Time of the newest sample of `source` (fresh or not).
    pub fn received_s(&self, source: Source) -> Option<f64> {
        self.samples[source.index()].map(|s| s.received_s)
    }

    /// Whether teleop overrides the phase's source now.
    pub fn teleop_active(&self, now_s: f64) -> bool {
        self.fresh(Source::Teleop, now_s).is_some()
    }

    /// The output for this tick. `wanted` is the phase's source (None: hold); `allow_teleop`
    /// false (estop) holds even when teleop is fresh.
    pub fn tick(
        &mut self,
        wanted: Option<Source>,
        allow_teleop: bool,
        now_s: f64,
    ) -> Option<MuxOutput> {
        let chosen = if allow_teleop && self.teleop_active(now_s) {
            Some(Source::Teleop)
        } else {
            wanted
        };
        let sample = chosen.and_then(|s| self.fresh(s, now_s).map(|(t, _)| (s, t)));
        let output = match (sample, self.last) {
            (Some((source, target)), last) => {
                let forwarded = Forwarded::Source(source);
                if let Some(last) = last {
                    if last.forwarded != forwarded {
                        self.blend = (self.params.handover_s > 0.0).then_some(Blend {
                            from: last.targets,
                            start_s: now_s,
                        });
                    }
                }
                let mut targets = target;
                if let Some(blend) = self.blend {
                    let s = (now_s - blend.start_s) / self.params.handover_s;
                    if s >= 1.0 {
                        self.blend = None;
                    } else {
                        targets = blend.from.interpolate(&target, smoothstep(s));
                    }
                }
                MuxOutput { targets, forwarded }
            }
            (None, Some(last)) => {
                self.blend = None;
                MuxOutput {
                    targets: last.targets,
                    forwarded: Forwarded::Hold,
                }
            }
            (None, None) => return None,
        };
        let output = self.guard(output);
        self.forwarded_counts[match output.forwarded {
            Forwarded::Source(s) => s.index(),
            Forwarded::Hold => 3,
        }] += 1;
        self.last = Some(output);
        Some(output)
    }

    /// Limits the head step from the last output to `max_head_step_m`.
    fn guard(&mut self, mut output: MuxOutput) -> MuxOutput {
        if let Some(last) = self.last {
            let from = last.targets.head_position();
            let step = output.targets.head_position() - from;
            let norm = step.norm();
            if norm > self.params.max_head_step_m {
                self.head_steps_clamped += 1;
                let limited = from + step * (self.params.max_head_step_m / norm);
                output.targets.head.translation = Translation3::from(limited);
            }
        }
        output
    }

    pub fn last(&self) -> Option<&MuxOutput> {
        self.last.as_ref()
    }

    pub fn blending(&self) -> bool {
        self.blend.is_some()
    }

    pub fn head_steps_clamped(&self) -> u64 {
        self.head_steps_clamped
    }

    /// Messages forwarded per source (navigation, reaching, teleop) and holds.
    pub fn forwarded_counts(&self) -> [u64; 4] {
        self.forwarded_counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64) -> Targets {
        let p = |dx: f64, dy: f64, z: f64| {
            Isometry3::from_parts(
                Translation3::new(x + dx, y + dy, z),
                UnitQuaternion::identity(),
            )
        };
        Targets {
            head: p(0.0, 0.0, 1.2),
            left_hand: p(0.2, 0.15, 0.7),
            right_hand: p(0.2, -0.15, 0.7),
        }
    }

    fn mux() -> Mux {
        Mux::new(MuxParams {
            source_timeout_s: 0.5,
            teleop_timeout_s: 0.3,
            handover_s: 1.0,
            max_head_step_m: 0.05,
        })
    }

    #[test]
    fn nothing_before_the_first_sample_then_hold_when_stale() {
        let mut m = mux();
        assert!(m.tick(Some(Source::Navigation), true, 0.0).is_none());
        m.on_sample(Source::Navigation, at(1.0, 0.0), 0.0);
        let out = m.tick(Some(Source::Navigation), true, 0.1).unwrap();
        assert_eq!(out.forwarded, Forwarded::Source(Source::Navigation));
        // Stale: the last output is held, marked as a hold.
        let out = m.tick(Some(Source::Navigation), true, 0.7).unwrap();
        assert_eq!(out.forwarded, Forwarded::Hold);
        assert_eq!(out.targets, at(1.0, 0.0));
    }

    #[test]
    fn only_the_phase_source_is_forwarded_and_teleop_overrides_while_fresh() {
        let mut m = mux();
        m.on_sample(Source::Navigation, at(1.0, 0.0), 0.0);
        m.on_sample(Source::Reaching, at(1.0, 0.01), 0.0);
        assert_eq!(
            m.tick(Some(Source::Navigation), true, 0.0)
                .unwrap()
                .forwarded,
            Forwarded::Source(Source::Navigation)
        );
        m.on_sample(Source::Teleop, at(1.0, 0.02), 0.1);
        assert_eq!(
            m.tick(Some(Source::Navigation), true, 0.2)
                .unwrap()
                .forwarded,
            Forwarded::Source(Source::Teleop)
        );
        // estop: teleop is not forwarded either.
        assert_eq!(
            m.tick(None, false, 0.25).unwrap().forwarded,
            Forwarded::Hold
        );
        // Teleop stale after 0.3 s: back to the phase source.
        m.on_sample(Source::Navigation, at(1.0, 0.0), 0.45);
        assert_eq!(
            m.tick(Some(Source::Navigation), true, 0.5)
                .unwrap()
                .forwarded,
            Forwarded::Source(Source::Navigation)
        );
    }

    #[test]
    fn a_source_switch_blends_smoothly_without_the_guard() {
        let mut m = mux();
        m.on_sample(Source::Navigation, at(1.0, 0.0), 0.0);
        m.tick(Some(Source::Navigation), true, 0.0);
        // Reaching's targets start 0.3 m away: a jump if forwarded as they are.
        let dt = 0.02;
        let mut last = m.last().unwrap().targets.head_position();
        let mut max_step: f64 = 0.0;
        for i in 1..=60 {
            let t = i as f64 * dt;
            m.on_sample(Source::Reaching, at(1.0, 0.3), t);
            let out = m.tick(Some(Source::Reaching), true, t).unwrap();
            assert_eq!(out.forwarded, Forwarded::Source(Source::Reaching));
            let p = out.targets.head_position();
            max_step = max_step.max((p - last).norm());
            last = p;
        }
        // Smoothstep's peak rate is 1.5 × 0.3 m / 1 s = 0.45 m/s: 9 mm per 20 ms tick.
        assert!(max_step < 0.0095, "{max_step}");
        assert_eq!(m.head_steps_clamped(), 0);
        assert!((last - at(1.0, 0.3).head_position()).norm() < 1e-9);
    }

    #[test]
    fn the_guard_limits_head_steps_when_there_is_no_blend() {
        let mut m = Mux::new(MuxParams {
            handover_s: 0.0,
            ..mux().params
        });
        m.on_sample(Source::Navigation, at(1.0, 0.0), 0.0);
        m.tick(Some(Source::Navigation), true, 0.0);
        m.on_sample(Source::Navigation, at(2.0, 0.0), 0.02);
        let out = m.tick(Some(Source::Navigation), true, 0.02).unwrap();
        assert!((out.targets.head_position().x - 1.05).abs() < 1e-12);
        assert_eq!(m.head_steps_clamped(), 1);
    }

    #[test]
    fn invalid_messages_are_refused() {
        let mut msg = HandEyeTargets::default();
        msg.head.orientation.w = 1.0;
        msg.left_hand.orientation.w = 1.0;
        msg.right_hand.orientation.w = 1.0;
        assert!(Targets::from_message(&msg).is_ok());
        msg.left_hand.position.y = f64::NAN;
        assert!(Targets::from_message(&msg).is_err());
        msg.left_hand.position.y = 0.0;
        msg.right_hand.orientation.w = 0.5;
        assert!(Targets::from_message(&msg).is_err());
    }
}
