//! Between two updates of the high level (10–30 Hz) the controller ticks several times; jumping to each
//! new target would inject steps into the policy's goal. The interpolator moves from wherever the
//! command is to the newest target over `blend_s` (linear for positions, slerp for rotations), and
//! reports when no update came for `stale_after_s` (the controller then holds the last good pose).

use crate::observation::SiteTargets;
use nalgebra::{Isometry3, Translation3};

#[derive(Debug, Clone)]
pub struct TargetInterpolator {
    from: SiteTargets,
    to: SiteTargets,
    start_s: f64,
    blend_s: f64,
    stale_after_s: f64,
    last_update_s: f64,
}

fn blend(a: &Isometry3<f64>, b: &Isometry3<f64>, alpha: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, alpha);
    // slerp is undefined for exactly opposite rotations; fall back to the newer one there.
    let r = a
        .rotation
        .try_slerp(&b.rotation, alpha, 1e-9)
        .unwrap_or(b.rotation);
    Isometry3::from_parts(Translation3::from(t), r)
}

impl TargetInterpolator {
    /// Starts holding `initial` (normally the measured site poses) at time `now_s`.
    pub fn new(initial: SiteTargets, now_s: f64, blend_s: f64, stale_after_s: f64) -> Self {
        TargetInterpolator {
            from: initial,
            to: initial,
            start_s: now_s,
            blend_s: blend_s.max(0.0),
            stale_after_s,
            last_update_s: now_s,
        }
    }

    /// A new target from the high level.
    pub fn update(&mut self, target: SiteTargets, now_s: f64) {
        self.from = self.sample(now_s);
        self.to = target;
        self.start_s = now_s;
        self.last_update_s = now_s;
    }

    /// Jumps to `target` with no blend (for resets and after a hold).
    pub fn reset(&mut self, target: SiteTargets, now_s: f64) {
        self.from = target;
        self.to = target;
        self.start_s = now_s;
        self.last_update_s = now_s;
    }

    /// The command at `now_s`.
    pub fn sample(&self, now_s: f64) -> SiteTargets {
        let alpha = if self.blend_s <= 0.0 {
            1.0
        } else {
            ((now_s - self.start_s) / self.blend_s).clamp(0.0, 1.0)
        };
        SiteTargets {
            head: blend(&self.from.head, &self.to.head, alpha),
            left_hand: blend(&self.from.left_hand, &self.to.left_hand, alpha),
            right_hand: blend(&self.from.right_hand, &self.to.right_hand, alpha),
        }
    }

    /// The newest target received.
    pub fn latest(&self) -> &SiteTargets {
        &self.to
    }

    /// Seconds since the last update.
    pub fn age_s(&self, now_s: f64) -> f64 {
        now_s - self.last_update_s
    }

    pub fn is_stale(&self, now_s: f64) -> bool {
        self.age_s(now_s) > self.stale_after_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn at(x: f64, yaw: f64) -> SiteTargets {
        let p = Isometry3::new(Vector3::new(x, 0.0, 1.0), Vector3::new(0.0, 0.0, yaw));
        SiteTargets {
            head: p,
            left_hand: p,
            right_hand: p,
        }
    }

    #[test]
    fn blends_without_jumps_and_reaches_the_target() {
        let mut it = TargetInterpolator::new(at(0.0, 0.0), 0.0, 0.1, 0.5);
        it.update(at(1.0, 1.0), 0.0);
        let half = it.sample(0.05);
        assert!((half.head.translation.x - 0.5).abs() < 1e-12);
        assert!((half.head.rotation.angle() - 0.5).abs() < 1e-12);
        let end = it.sample(0.2).head.to_homogeneous() - at(1.0, 1.0).head.to_homogeneous();
        assert!(end.norm() < 1e-12);
        // A new update mid-blend starts from where the command is, not from the old target.
        let mut it = TargetInterpolator::new(at(0.0, 0.0), 0.0, 0.1, 0.5);
        it.update(at(1.0, 0.0), 0.0);
        it.update(at(2.0, 0.0), 0.05);
        assert!((it.sample(0.05).head.translation.x - 0.5).abs() < 1e-12);
    }

    #[test]
    fn reports_staleness() {
        let mut it = TargetInterpolator::new(at(0.0, 0.0), 0.0, 0.1, 0.5);
        assert!(!it.is_stale(0.4));
        assert!(it.is_stale(0.6));
        it.update(at(1.0, 0.0), 0.6);
        assert!(!it.is_stale(0.7));
    }
}
