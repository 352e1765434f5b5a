//! TAP-Vid metrics (Doersch et al., 2022) for one tracker run over sequences with exact ground truth.
//!
//! Evaluated on every frame after the query frame ("query first" protocol):
//! - δ^x: fraction of ground-truth-visible frames where the prediction lies within x px, for
//!   x ∈ {1, 2, 4, 8, 16}; δ_avg is their mean.
//! - occlusion accuracy: fraction of frames whose predicted visibility equals the truth.
//! - Jaccard at x: TP / (TP + FP + FN) with TP = visible in both and within x, FP = predicted
//!   visible but occluded or farther than x, FN = truly visible but predicted occluded or farther
//!   than x; average Jaccard is its mean over the same thresholds.
//!
//! Thresholds are in pixels of the 640×480 frames (TAP-Vid resizes to 256×256 first, so these are
//! about 2.5× stricter in x).

use crate::synth::GroundTruth;
use crate::Estimate;

pub const THRESHOLDS_PX: [f64; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// Accumulated counts; add runs with [`Counts::add`], read figures with [`Counts::summary`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counts {
    visible_frames: u64,
    within: [u64; 5],
    frames: u64,
    occlusion_correct: u64,
    tp: [u64; 5],
    fp: [u64; 5],
    false_neg: [u64; 5],
}

/// The figures of one set of runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub delta: [f64; 5],
    pub delta_avg: f64,
    pub occlusion_accuracy: f64,
    pub jaccard: [f64; 5],
    pub average_jaccard: f64,
    pub frames: u64,
}

impl Counts {
    /// Adds one point's predictions against its truth (the slices are aligned frame by frame and
    /// exclude the query frame).
    pub fn add(&mut self, truth: &[GroundTruth], predicted: &[Estimate]) {
        for (g, p) in truth.iter().zip(predicted) {
            self.frames += 1;
            if g.visible == p.visible {
                self.occlusion_correct += 1;
            }
            let dist = if g.visible {
                ((g.x - p.point.x).powi(2) + (g.y - p.point.y).powi(2)).sqrt()
            } else {
                f64::INFINITY
            };
            if g.visible {
                self.visible_frames += 1;
            }
            for (k, thr) in THRESHOLDS_PX.iter().enumerate() {
                let close = dist <= *thr;
                if g.visible && close {
                    self.within[k] += 1;
                }
                match (g.visible, p.visible) {
                    (true, true) if close => self.tp[k] += 1,
                    (true, true) => {
                        self.fp[k] += 1;
                        self.false_neg[k] += 1;
                    }
                    (true, false) => self.false_neg[k] += 1,
                    (false, true) => self.fp[k] += 1,
                    (false, false) => {}
                }
            }
        }
    }

    pub fn merge(&mut self, other: &Counts) {
        self.visible_frames += other.visible_frames;
        self.frames += other.frames;
        self.occlusion_correct += other.occlusion_correct;
        for k in 0..5 {
            self.within[k] += other.within[k];
            self.tp[k] += other.tp[k];
            self.fp[k] += other.fp[k];
            self.false_neg[k] += other.false_neg[k];
        }
    }

    pub fn summary(&self) -> Summary {
        let ratio = |a: u64, b: u64| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        let mut delta = [0.0; 5];
        let mut jaccard = [0.0; 5];
        for k in 0..5 {
            delta[k] = ratio(self.within[k], self.visible_frames);
            jaccard[k] = ratio(self.tp[k], self.tp[k] + self.fp[k] + self.false_neg[k]);
        }
        Summary {
            delta,
            delta_avg: delta.iter().sum::<f64>() / 5.0,
            occlusion_accuracy: ratio(self.occlusion_correct, self.frames),
            jaccard,
            average_jaccard: jaccard.iter().sum::<f64>() / 5.0,
            frames: self.frames,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PixelPoint;

    fn est(x: f64, y: f64, visible: bool) -> Estimate {
        Estimate {
            point: PixelPoint::new(x, y),
            visible,
            confidence: 1.0,
        }
    }

    #[test]
    fn perfect_predictions_score_one() {
        let truth = vec![
            GroundTruth {
                x: 1.0,
                y: 2.0,
                visible: true,
            },
            GroundTruth {
                x: 3.0,
                y: 4.0,
                visible: false,
            },
        ];
        let mut c = Counts::default();
        c.add(&truth, &[est(1.0, 2.0, true), est(0.0, 0.0, false)]);
        let s = c.summary();
        assert_eq!(s.delta_avg, 1.0);
        assert_eq!(s.occlusion_accuracy, 1.0);
        assert_eq!(s.average_jaccard, 1.0);
    }

    #[test]
    fn errors_count_per_threshold() {
        // 3 px off: outside 1 and 2, inside 4, 8, 16. A false "visible" on an occluded frame is an FP.
        let truth = vec![
            GroundTruth {
                x: 0.0,
                y: 0.0,
                visible: true,
            },
            GroundTruth {
                x: 0.0,
                y: 0.0,
                visible: false,
            },
        ];
        let mut c = Counts::default();
        c.add(&truth, &[est(3.0, 0.0, true), est(0.0, 0.0, true)]);
        let s = c.summary();
        assert_eq!(s.delta, [0.0, 0.0, 1.0, 1.0, 1.0]);
        assert_eq!(s.occlusion_accuracy, 0.5);
        // thr 1, 2: TP 0, FP 2, FN 1 -> 0; thr 4+: TP 1, FP 1, FN 0 -> 0.5
        assert_eq!(s.jaccard, [0.0, 0.0, 0.5, 0.5, 0.5]);
    }
}
