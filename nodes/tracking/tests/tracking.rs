//! Behaviour of the tracker on images with exact ground truth.

use opencv::core::{Mat, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::SeedableRng;
use tracking::lk::{LkBackend, LkConfig};
use tracking::synth::{self, Motion, SequenceSpec};
use tracking::{PixelFormat, PixelPoint, PointTracker, QueryRejection};

const PERIOD_NS: i64 = 33_333_333;

fn lk_tracker(history: usize) -> PointTracker {
    PointTracker::new(
        Box::new(LkBackend::new(LkConfig::default()).unwrap()),
        history,
        1_000,
    )
}

/// A textured 640×480 RGB image translated by (dx, dy) pixels (sub-pixel, bilinear).
fn shifted(texture: &Mat, dx: f64, dy: f64) -> Mat {
    let m = Mat::from_slice_2d(&[[1.0, 0.0, dx - 100.0], [0.0, 1.0, dy - 100.0]]).unwrap();
    let mut out = Mat::default();
    imgproc::warp_affine(
        texture,
        &mut out,
        &m,
        Size::new(640, 480),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_REFLECT,
        Scalar::all(0.0),
    )
    .unwrap();
    out
}

#[test]
fn a_point_under_a_known_shift_lands_within_one_pixel() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let texture = synth::texture(&mut rng, 900, 700).unwrap();
    let step = (3.7, -2.3);
    let mut tracker = lk_tracker(30);
    tracker
        .push_image(0, &shifted(&texture, 0.0, 0.0), PixelFormat::Rgb8)
        .unwrap();
    let start = PixelPoint::new(301.0, 222.0);
    tracker.query(0, start).unwrap();
    let mut last = None;
    for k in 1..=20 {
        let (dx, dy) = (step.0 * k as f64, step.1 * k as f64);
        let update = tracker
            .push_image(k * PERIOD_NS, &shifted(&texture, dx, dy), PixelFormat::Rgb8)
            .unwrap()
            .unwrap();
        assert!(
            update.estimate.visible,
            "frame {k}: lost under a pure shift"
        );
        last = Some((update, PixelPoint::new(start.x + dx, start.y + dy)));
    }
    let (update, truth) = last.unwrap();
    let err = update.estimate.point.distance(&truth);
    assert!(err < 1.0, "error after 20 shifted frames: {err:.3} px");
    assert!(update.estimate.confidence > 0.5 && update.estimate.confidence <= 1.0);
}

#[test]
fn points_under_a_known_homography_land_within_one_pixel() {
    let mut spec = SequenceSpec::new(
        "test-homography",
        5,
        Motion::Homography {
            pan_px: (2.0, 1.0),
            rotation_rad: 0.08,
            scale: 0.08,
            perspective: 0.1,
        },
    );
    spec.frames = 24;
    spec.points = 6;
    let seq = synth::render(&spec).unwrap();
    let mut within = 0;
    let mut total = 0;
    for truth in &seq.truth {
        let mut tracker = lk_tracker(30);
        let mut last = None;
        for (t, frame) in seq.frames.iter().enumerate() {
            let u = tracker
                .push_image(t as i64 * PERIOD_NS, frame, PixelFormat::Rgb8)
                .unwrap();
            if t == 0 {
                tracker
                    .query(0, PixelPoint::new(truth[0].x, truth[0].y))
                    .unwrap();
            } else {
                last = u;
            }
        }
        let g = truth.last().unwrap();
        if !g.visible {
            continue;
        }
        total += 1;
        let e = last.unwrap().estimate;
        if e.visible && e.point.distance(&PixelPoint::new(g.x, g.y)) < 1.0 {
            within += 1;
        }
    }
    assert!(total >= 4, "the sequence should keep most points in view");
    assert_eq!(
        within, total,
        "{within} of {total} visible points within 1 px after 24 frames"
    );
}

#[test]
fn an_occluded_point_is_invisible_and_reacquired_after_the_occluder_leaves() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let texture = synth::texture(&mut rng, 900, 700).unwrap();
    let mut occluder_tex = synth::texture(&mut rng, 200, 200).unwrap();
    // A flat-ish, different patch: the occluder has its own texture.
    imgproc::circle(
        &mut occluder_tex,
        opencv::core::Point::new(100, 100),
        30,
        Scalar::new(20.0, 200.0, 40.0, 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let point = PixelPoint::new(320.0, 240.0);
    let mut tracker = lk_tracker(30);
    let occluded_frames = 8..14;
    let mut saw_hidden = 0;
    let mut reacquired_at = None;
    for k in 0..30i64 {
        let (dx, dy) = (1.5 * k as f64, 0.5 * k as f64);
        let mut frame = shifted(&texture, dx, dy);
        if occluded_frames.contains(&k) {
            // A 60×60 square of other texture over the point (moving a little).
            let roi = opencv::core::Rect::new(
                (point.x + dx) as i32 - 30 + (k as i32 - 8),
                (point.y + dy) as i32 - 30,
                60,
                60,
            );
            let src = Mat::roi(&occluder_tex, opencv::core::Rect::new(40, 40, 60, 60)).unwrap();
            let mut dst = Mat::roi_mut(&mut frame, roi).unwrap();
            src.copy_to(&mut dst).unwrap();
        }
        let u = tracker
            .push_image(k * PERIOD_NS, &frame, PixelFormat::Rgb8)
            .unwrap();
        if k == 0 {
            tracker.query(0, point).unwrap();
            continue;
        }
        let e = u.unwrap().estimate;
        let truth = PixelPoint::new(point.x + dx, point.y + dy);
        if occluded_frames.contains(&k) {
            assert!(
                !e.visible || e.point.distance(&truth) < 2.0,
                "frame {k}: visible but off the point: {e:?} vs {truth:?}"
            );
            if !e.visible {
                saw_hidden += 1;
                assert_eq!(e.confidence, 0.0);
            }
        } else if k >= occluded_frames.end && e.visible && reacquired_at.is_none() {
            assert!(
                e.point.distance(&truth) < 1.5,
                "re-acquired off the point: {:?} vs {truth:?}",
                e.point
            );
            reacquired_at = Some(k);
        }
    }
    assert!(
        saw_hidden >= 5,
        "only {saw_hidden} of 6 fully occluded frames reported invisible"
    );
    let at = reacquired_at.expect("never re-acquired after the occluder left");
    assert!(
        at <= occluded_frames.end + 2,
        "re-acquired only at frame {at}"
    );
}

#[test]
fn a_query_about_an_older_image_is_tracked_to_the_newest() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let texture = synth::texture(&mut rng, 900, 700).unwrap();
    let mut tracker = lk_tracker(20);
    for k in 0..15i64 {
        tracker
            .push_image(
                k * PERIOD_NS,
                &shifted(&texture, 2.0 * k as f64, -(k as f64)),
                PixelFormat::Rgb8,
            )
            .unwrap();
    }
    // Query about frame 4 (10 frames old).
    let q = PixelPoint::new(250.0, 200.0);
    let (id, updates) = tracker.query(4 * PERIOD_NS, q).unwrap();
    assert_eq!(updates.len(), 11, "the query frame plus the 10 newer ones");
    let newest = updates.last().unwrap();
    assert_eq!(newest.stamp_ns, 14 * PERIOD_NS);
    assert_eq!(newest.query_id, id);
    let truth = PixelPoint::new(q.x + 2.0 * 10.0, q.y - 10.0);
    assert!(
        newest.estimate.visible && newest.estimate.point.distance(&truth) < 1.0,
        "{:?} vs {truth:?}",
        newest.estimate
    );
}

#[test]
fn bad_queries_are_refused_and_answered_invisible() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let texture = synth::texture(&mut rng, 900, 700).unwrap();
    let mut tracker = lk_tracker(5);
    assert!(matches!(
        tracker.query(0, PixelPoint::new(1.0, 1.0)),
        Err((1, QueryRejection::EmptyHistory))
    ));
    for k in 0..8i64 {
        tracker
            .push_image(
                k * PERIOD_NS,
                &shifted(&texture, k as f64, 0.0),
                PixelFormat::Rgb8,
            )
            .unwrap();
    }
    // Frame 1 fell out of the 5-image history.
    match tracker.query(PERIOD_NS, PixelPoint::new(100.0, 100.0)) {
        Err((2, QueryRejection::NotInHistory { len: 5, .. })) => {}
        other => panic!("expected NotInHistory, got {other:?}"),
    }
    for bad in [
        PixelPoint::new(640.0, 10.0),
        PixelPoint::new(-0.5, 10.0),
        PixelPoint::new(f64::NAN, 3.0),
    ] {
        match tracker.query(7 * PERIOD_NS, bad) {
            Err((
                _,
                QueryRejection::OutsideImage {
                    width: 640,
                    height: 480,
                    ..
                },
            )) => {}
            other => panic!("expected OutsideImage for {bad:?}, got {other:?}"),
        }
    }
    // The refused query keeps answering visible = false on new images.
    let u = tracker
        .push_image(
            8 * PERIOD_NS,
            &shifted(&texture, 8.0, 0.0),
            PixelFormat::Rgb8,
        )
        .unwrap()
        .unwrap();
    assert!(!u.estimate.visible);
    assert_eq!(u.query_id, 5);
    // A reset forgets it: no answers until the next query.
    tracker.reset();
    assert!(tracker
        .push_image(
            9 * PERIOD_NS,
            &shifted(&texture, 9.0, 0.0),
            PixelFormat::Rgb8
        )
        .unwrap()
        .is_none());
}

#[test]
fn wrongly_typed_images_are_errors_not_panics() {
    let mut tracker = lk_tracker(5);
    let gray =
        Mat::new_rows_cols_with_default(48, 64, opencv::core::CV_8UC1, Scalar::all(0.0)).unwrap();
    assert!(tracker.push_image(0, &gray, PixelFormat::Rgb8).is_err());
    assert!(tracker
        .push_image(0, &Mat::default(), PixelFormat::Mono8)
        .is_err());
    assert!(tracking::image::mat_from_bytes(&[0u8; 10], 4, 4, 4, PixelFormat::Mono8).is_err());
    let m = tracking::image::mat_from_bytes(&[7u8; 20], 4, 4, 5, PixelFormat::Mono8).unwrap();
    assert_eq!((m.cols(), m.rows()), (4, 4));
}

/// A beige 640×480 image with a few dark lines and a small disk of the same luma as the beige
/// but another colour (a yellow ball on a shelf board), centred at `(x, y)`.
fn isoluminant_disk(x: f64, y: f64) -> Mat {
    let beige = Scalar::new(210.0, 190.0, 160.0, 0.0);
    // Rec. 601 luma 193 like the beige's 192.5, but yellow.
    let yellow = Scalar::new(230.0, 200.0, 60.0, 0.0);
    let mut img = Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC3, beige).unwrap();
    for k in 0..6 {
        let y0 = 60 + 70 * k;
        imgproc::line(
            &mut img,
            opencv::core::Point::new(0, y0),
            opencv::core::Point::new(639, y0),
            Scalar::new(60.0, 50.0, 40.0, 0.0),
            2,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    // Drawn at 1/16 px precision.
    imgproc::circle(
        &mut img,
        opencv::core::Point::new((x * 16.0).round() as i32, (y * 16.0).round() as i32),
        4 * 16,
        yellow,
        -1,
        imgproc::LINE_AA,
        4,
    )
    .unwrap();
    img
}

/// Largest error (px) over a 20-frame walk of the disk, `None` when the track was lost.
fn track_isoluminant_disk(config: LkConfig) -> Option<f64> {
    let mut tracker = PointTracker::new(Box::new(LkBackend::new(config).unwrap()), 30, 1_000);
    let start = PixelPoint::new(300.0, 170.0);
    tracker
        .push_image(0, &isoluminant_disk(start.x, start.y), PixelFormat::Rgb8)
        .unwrap();
    tracker.query(0, start).unwrap();
    let mut worst: f64 = 0.0;
    for k in 1..=20 {
        let truth = PixelPoint::new(start.x + 1.5 * k as f64, start.y + 0.5 * k as f64);
        let update = tracker
            .push_image(
                k * PERIOD_NS,
                &isoluminant_disk(truth.x, truth.y),
                PixelFormat::Rgb8,
            )
            .unwrap()
            .unwrap();
        if !update.estimate.visible {
            return None;
        }
        worst = worst.max(update.estimate.point.distance(&truth));
    }
    Some(worst)
}

#[test]
fn a_target_of_the_backgrounds_luma_is_tracked_on_its_colour() {
    let worst = track_isoluminant_disk(LkConfig::default())
        .expect("the colour projection keeps the disk in sight");
    assert!(worst < 1.0, "largest error {worst:.2} px");
    // On luma alone the disk is invisible: the track is lost or stays on the background.
    let luma = track_isoluminant_disk(LkConfig {
        color_projection: false,
        ..LkConfig::default()
    });
    assert!(luma.is_none_or(|e| e > 5.0), "luma tracked it: {luma:?}");
}
