//! Bad input to the edge detector and the ray functions: typed errors, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_spmodel::{EntityKind, Location, UncertainLocation};
use cps_vision::VisionError;
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::edges::{
    EdgeDetector, EdgeOptions, RigView, TrinocularOptions, VerticalReference,
    detect_vertical_edges, match_trinocular, ray_from_column, to_gray, triangulate,
};
use image::{DynamicImage, GrayImage, ImageBuffer, Luma, Rgb};
use nalgebra::{DMatrix, Matrix3, Vector3};

fn camera() -> Camera {
    let sensor = SensorConstants {
        cx: 31.5,
        cy: 31.5,
        ..SensorConstants::default()
    };
    Camera::new(sensor, 8.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap()
}

fn step_image(w: u32, h: u32) -> GrayImage {
    GrayImage::from_fn(w, h, |u, _| Luma([if u < w / 2 { 40 } else { 200 }]))
}

#[test]
fn blank_image_gives_no_edges() {
    for v in [0u8, 128, 255] {
        let img = GrayImage::from_pixel(640, 480, Luma([v]));
        let e = detect_vertical_edges(&img, None, &EdgeOptions::default()).unwrap();
        assert!(e.is_empty());
        let e = detect_vertical_edges(&img, Some(&camera()), &EdgeOptions::default()).unwrap();
        assert!(e.is_empty());
    }
}

#[test]
fn tiny_images_are_refused() {
    for (w, h) in [(0, 0), (1, 1), (15, 100), (100, 15), (0, 480)] {
        let img = GrayImage::new(w, h);
        let err = detect_vertical_edges(&img, None, &EdgeOptions::default()).unwrap_err();
        assert!(
            matches!(err, VisionError::ImageTooSmall { width, height, .. } if width == w && height == h),
            "{err}"
        );
    }
    // The smallest accepted size works (and holds no edge of the default minimum length).
    let e = detect_vertical_edges(&step_image(16, 16), None, &EdgeOptions::default()).unwrap();
    assert!(e.is_empty());
    let o = EdgeOptions {
        min_length: 5.0,
        ..EdgeOptions::default()
    };
    let e = detect_vertical_edges(&step_image(16, 16), None, &o).unwrap();
    assert_eq!(e.len(), 1);
}

#[test]
fn sixteen_bit_and_colour_images_are_converted() {
    let g8 = step_image(64, 64);
    let want = detect_vertical_edges(&g8, None, &EdgeOptions::default()).unwrap();
    assert_eq!(want.len(), 1);
    let g16: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(64, 64, |u, v| {
        Luma([u16::from(g8.get_pixel(u, v).0[0]) * 257])
    });
    let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> = ImageBuffer::from_fn(64, 64, |u, v| {
        let p = g8.get_pixel(u, v).0[0];
        Rgb([p, p, p])
    });
    let rgbf = DynamicImage::ImageRgb8(rgb.clone()).to_rgb32f();
    for img in [
        DynamicImage::ImageLuma16(g16),
        DynamicImage::ImageRgb8(rgb),
        DynamicImage::ImageRgb32F(rgbf),
        DynamicImage::ImageLuma8(g8.clone()),
    ] {
        let gray = to_gray(&img).unwrap();
        let got = detect_vertical_edges(&gray, None, &EdgeOptions::default()).unwrap();
        assert_eq!(got.len(), 1);
        assert!((got[0].column - want[0].column).abs() < 1e-3);
    }
}

#[test]
fn nan_camera_parameters_are_typed_errors() {
    let img = step_image(64, 64);
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut cam = camera();
    cam.kappa1 = f64::NAN;
    assert!(matches!(
        det.detect(&img, Some(&cam)),
        Err(VisionError::NonFiniteParameter { name: "kappa1" })
    ));
    let mut cam = camera();
    cam.f = f64::NAN;
    assert!(matches!(
        det.detect(&img, Some(&cam)),
        Err(VisionError::NonFiniteParameter { .. })
    ));
    let mut cam = camera();
    cam.sensor.cx = f64::INFINITY;
    assert!(matches!(
        det.detect(&img, Some(&cam)),
        Err(VisionError::NonFiniteParameter { .. })
    ));
    let mut cam = camera();
    cam.f = -1.0;
    assert!(matches!(
        det.detect(&img, Some(&cam)),
        Err(VisionError::InvalidParameter { .. })
    ));
    // A NaN-producing custom undistortion.
    let nan = |_: f64, _: f64| (f64::NAN, 0.0);
    assert!(matches!(
        det.detect_with(&img, Some(&nan), None),
        Err(VisionError::NonFiniteEdgeInput { .. })
    ));
    // And the ray side.
    let e = det.detect(&img, Some(&camera())).unwrap();
    let mut bad = camera();
    bad.kappa1 = f64::NAN;
    assert!(cps_vision::edges::edge_ray(&e[0], &bad).is_err());
    let mut e0 = e[0].clone();
    e0.column = f64::NAN;
    assert!(matches!(
        cps_vision::edges::edge_ray(&e0, &camera()),
        Err(VisionError::NonFiniteEdgeInput { .. })
    ));
}

#[test]
fn invalid_options_are_typed_errors() {
    type Edit = Box<dyn Fn(&mut EdgeOptions)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("smoothing_radius", Box::new(|o| o.smoothing_radius = 4)),
        ("low_threshold", Box::new(|o| o.low_threshold = f64::NAN)),
        ("low_threshold", Box::new(|o| o.low_threshold = 0.0)),
        ("high_threshold", Box::new(|o| o.high_threshold = 1.0)),
        ("max_angle_deg", Box::new(|o| o.max_angle_deg = 95.0)),
        ("min_length", Box::new(|o| o.min_length = -1.0)),
        ("min_chain_points", Box::new(|o| o.min_chain_points = 1)),
        (
            "vertical",
            Box::new(|o| o.vertical = VerticalReference::VanishingPoint([0.0, 0.0, 0.0])),
        ),
        (
            "vertical",
            Box::new(|o| o.vertical = VerticalReference::VanishingPoint([f64::NAN, 1.0, 0.0])),
        ),
    ];
    for (name, f) in cases {
        let mut o = EdgeOptions::default();
        f(&mut o);
        match EdgeDetector::new(o) {
            Err(VisionError::InvalidEdgeOption { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn degenerate_rays_and_triangulation() {
    assert!(ray_from_column(f64::NAN, 0.1, 320.0, 500.0, 0.0).is_err());
    assert!(ray_from_column(300.0, 0.1, 320.0, 0.0, 0.0).is_err());
    let r = ray_from_column(300.0, 0.1, 320.0, 500.0, 0.0).unwrap();
    assert!(matches!(
        triangulate(std::slice::from_ref(&r)),
        Err(VisionError::DegenerateTriangulation { .. })
    ));
    // Parallel rays.
    let r2 = r.in_reference(&Location::new(0.0, 0.3, 0.0));
    assert!(matches!(
        triangulate(&[r.clone(), r2]),
        Err(VisionError::DegenerateTriangulation { .. })
    ));
    // A point entity is not a ray.
    let p = UncertainLocation::centered(
        Location::new(1.0, 0.0, 0.0),
        EntityKind::Point,
        DMatrix::identity(2, 2),
    )
    .unwrap();
    assert!(triangulate(&[r, p]).is_err());
    // Bad trinocular options; empty views are fine.
    let cam = camera();
    let v = RigView {
        edges: &[],
        camera: &cam,
        x_rc: Location::identity(),
    };
    let mut o = TrinocularOptions::default();
    assert!(match_trinocular([v, v, v], &o).unwrap().is_empty());
    o.alpha = 1.5;
    assert!(matches!(
        match_trinocular([v, v, v], &o),
        Err(VisionError::InvalidEdgeOption { name: "alpha", .. })
    ));
}
