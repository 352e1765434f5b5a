//! The goal pixel transfer on synthetic textured images with a known homography between them,
//! and its refusals.

use arbiter::transfer::{transfer, FeatureMatcher, GreyImage, TransferError};
use arbiter::{MatcherKind, TransferParams};
use opencv::core::{Mat, Point, Scalar, Size, CV_64F, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};

/// A 640x480 grey image of random filled rectangles and circles (corners and blobs to match).
fn textured(seed: u64) -> Mat {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(90.0)).unwrap();
    for _ in 0..260 {
        let (x, y) = (rng.gen_range(0..640), rng.gen_range(0..480));
        let shade = Scalar::all(rng.gen_range(0..255) as f64);
        if rng.gen_bool(0.5) {
            let (w, h) = (rng.gen_range(6..40), rng.gen_range(6..40));
            imgproc::rectangle_points(
                &mut m,
                Point::new(x, y),
                Point::new(x + w, y + h),
                shade,
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
        } else {
            imgproc::circle(
                &mut m,
                Point::new(x, y),
                rng.gen_range(3..18),
                shade,
                -1,
                imgproc::LINE_AA,
                0,
            )
            .unwrap();
        }
    }
    m
}

fn grey(m: &Mat) -> GreyImage {
    GreyImage {
        width: m.cols() as u32,
        height: m.rows() as u32,
        data: m.data_bytes().unwrap().to_vec(),
    }
}

/// A zoom by `scale` about (cx, cy) followed by a shift: like stepping towards a surface.
fn homography(scale: f64, cx: f64, cy: f64, shift: (f64, f64)) -> Mat {
    let rows = [
        [scale, 0.0, cx - scale * cx + shift.0],
        [0.0, scale, cy - scale * cy + shift.1],
        [0.0, 0.0, 1.0],
    ];
    let mut h = Mat::new_rows_cols_with_default(3, 3, CV_64F, Scalar::all(0.0)).unwrap();
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            *h.at_2d_mut::<f64>(r as i32, c as i32).unwrap() = *v;
        }
    }
    h
}

fn apply(h: &Mat, p: (f64, f64)) -> (f64, f64) {
    let a = |r, c| *h.at_2d::<f64>(r, c).unwrap();
    let w = a(2, 0) * p.0 + a(2, 1) * p.1 + a(2, 2);
    (
        (a(0, 0) * p.0 + a(0, 1) * p.1 + a(0, 2)) / w,
        (a(1, 0) * p.0 + a(1, 1) * p.1 + a(1, 2)) / w,
    )
}

fn check_kind(kind: MatcherKind) {
    let params = TransferParams {
        matcher: kind,
        ..TransferParams::default()
    };
    let mut matcher = FeatureMatcher::new(kind, params.max_features, params.ratio).unwrap();
    let nav = textured(7);
    let goal = (300.0, 260.0);
    // The reach camera sees the goal's surroundings 1.8x larger, off-centre.
    let h = homography(1.8, goal.0, goal.1, (40.0, -60.0));
    let mut reach = Mat::default();
    imgproc::warp_perspective(
        &nav,
        &mut reach,
        &h,
        Size::new(640, 480),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_CONSTANT,
        Scalar::all(0.0),
    )
    .unwrap();
    let t = transfer(&mut matcher, &grey(&nav), goal, &grey(&reach), &params).unwrap();
    let truth = apply(&h, goal);
    let error = ((t.pixel.0 - truth.0).powi(2) + (t.pixel.1 - truth.1).powi(2)).sqrt();
    assert!(
        error < 2.0,
        "{kind:?}: {:?} vs {truth:?}, error {error:.2} px, {} inliers",
        t.pixel,
        t.inliers
    );
    assert!(t.inliers >= params.min_inliers as usize);

    // An unrelated view gives no transfer (too few consistent matches), not a wrong pixel.
    let unrelated = textured(99);
    match transfer(&mut matcher, &grey(&nav), goal, &grey(&unrelated), &params) {
        Err(
            TransferError::TooFewMatches(..)
            | TransferError::TooFewInliers { .. }
            | TransferError::Degenerate(_),
        ) => {}
        other => panic!("{kind:?}: unrelated images gave {other:?}"),
    }
    // A goal whose neighbourhood leaves the reach view maps outside it: refused.
    let h_far = homography(1.0, 0.0, 0.0, (-500.0, 0.0));
    let mut shifted = Mat::default();
    imgproc::warp_perspective(
        &nav,
        &mut shifted,
        &h_far,
        Size::new(640, 480),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_CONSTANT,
        Scalar::all(0.0),
    )
    .unwrap();
    assert!(transfer(&mut matcher, &grey(&nav), goal, &grey(&shifted), &params).is_err());
}

#[test]
fn orb_transfers_the_goal_through_a_zoom_and_refuses_unrelated_views() {
    check_kind(MatcherKind::Orb);
}

#[test]
fn sift_transfers_the_goal_through_a_zoom_and_refuses_unrelated_views() {
    check_kind(MatcherKind::Sift);
}

#[test]
fn grey_conversion_reads_rgb_bgr_and_mono_with_padding() {
    use msgs::sensor_msgs::msg::Image;
    let mut m = Image {
        width: 2,
        height: 1,
        encoding: "rgb8".into(),
        step: 8,
        data: vec![255, 0, 0, 0, 0, 255, 9, 9],
        ..Image::default()
    };
    assert_eq!(GreyImage::from_image(&m).unwrap().data, vec![76, 29]);
    m.encoding = "bgr8".into();
    assert_eq!(GreyImage::from_image(&m).unwrap().data, vec![29, 76]);
    m.encoding = "mono8".into();
    assert_eq!(GreyImage::from_image(&m).unwrap().data, vec![255, 0]);
    m.data.truncate(4);
    assert!(GreyImage::from_image(&m).is_err());
    m.encoding = "yuv422".into();
    assert!(GreyImage::from_image(&m).is_err());
}

mod depth_ray {
    use arbiter::robot::DepthImage;
    use arbiter::{transfer_by_depth, RayScene, TransferParams};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    use vision_geometry::camera::PinholeCamera;

    const W: u32 = 160;
    const H: u32 = 120;

    fn camera(f: f64) -> PinholeCamera {
        PinholeCamera {
            width: W,
            height: H,
            fx: f,
            fy: f,
            cx: 79.5,
            cy: 59.5,
        }
    }

    /// The reach camera's depth of a wall z = `wall_m` in its own frame, with a nearer box (at
    /// `box_m`) over the pixel rows `box_rows`.
    fn depth(wall_m: f32, box_m: f32, box_rows: std::ops::Range<u32>) -> DepthImage {
        let mut metres = vec![wall_m; (W * H) as usize];
        for v in box_rows {
            for u in 0..W {
                metres[(v * W + u) as usize] = box_m;
            }
        }
        DepthImage {
            width: W,
            height: H,
            metres,
        }
    }

    #[test]
    fn the_ray_meets_the_surface_the_reach_depth_sees() {
        let (nav, reach) = (camera(60.0), camera(110.0));
        // The navigation camera 0.1 m above (optical -y) and 0.05 m behind the reach camera,
        // pitched up by 20 degrees relative to it.
        let nav_in_reach = Isometry3::from_parts(
            Translation3::new(0.0, -0.1, -0.05),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians()),
        );
        let d = depth(0.8, 0.8, 0..0);
        let scene = RayScene {
            nav_camera: &nav,
            reach_camera: &reach,
            nav_in_reach: &nav_in_reach,
            depth: &d,
            depth_range_m: (0.1, 4.0),
        };
        let params = TransferParams::default();
        let goal = (90.0, 100.0);
        let t = transfer_by_depth(goal, &scene, &params).unwrap();
        // Truth: intersect the nav ray with the plane z = 0.8 of the reach frame.
        let dir = nav_in_reach.rotation * nav.deproject(goal.0, goal.1, 1.0).coords;
        let origin = nav_in_reach.translation.vector;
        let s = (0.8 - origin.z) / dir.z;
        let p = Point3::from(origin + dir * s);
        let truth = reach.project(&p).expect("in front of the reach camera");
        let error = ((t.pixel.0 - truth.0).powi(2) + (t.pixel.1 - truth.1).powi(2)).sqrt();
        assert!(error < 0.2, "{:?} vs {truth:?}", t.pixel);

        // A nearer box hides the hit from the reach camera (the rays differ: the box is not on
        // the navigation ray where the reach camera sees it): occluded, refused.
        let (_, v) = truth;
        let occluded = depth(0.8, 0.3, (v as u32 - 10)..(v as u32 + 10));
        let scene = RayScene {
            depth: &occluded,
            ..scene
        };
        assert!(transfer_by_depth(goal, &scene, &params).is_err());
    }
}
