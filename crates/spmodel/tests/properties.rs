//! Property tests of the location algebra (proptest).

use cps_spmodel::{Location, normalize_angle};
use proptest::prelude::*;
use std::f64::consts::PI;

fn loc() -> impl Strategy<Value = Location> {
    (-50.0..50.0f64, -50.0..50.0f64, -PI..PI).prop_map(|(x, y, p)| Location::new(x, y, p))
}

fn close(a: &Location, b: &Location, eps: f64) -> bool {
    (a.x - b.x).abs() < eps && (a.y - b.y).abs() < eps && normalize_angle(a.phi - b.phi).abs() < eps
}

proptest! {
    #[test]
    fn composition_is_associative(a in loc(), b in loc(), c in loc()) {
        let l = a.compose(&b).compose(&c);
        let r = a.compose(&b.compose(&c));
        prop_assert!(close(&l, &r, 1e-9), "{l:?} vs {r:?}");
    }

    #[test]
    fn inverse_cancels(a in loc()) {
        prop_assert!(close(&a.compose(&a.inverse()), &Location::identity(), 1e-9));
        prop_assert!(close(&a.inverse().compose(&a), &Location::identity(), 1e-9));
    }

    #[test]
    fn double_inverse_is_identity(a in loc()) {
        prop_assert!(close(&a.inverse().inverse(), &a, 1e-9));
    }

    #[test]
    fn inverse_of_composition(a in loc(), b in loc()) {
        // ⊖(a ⊕ b) = ⊖b ⊕ ⊖a
        prop_assert!(close(&a.compose(&b).inverse(), &b.inverse().compose(&a.inverse()), 1e-9));
    }

    #[test]
    fn relative_recovers_the_second(a in loc(), b in loc()) {
        prop_assert!(close(&a.compose(&a.relative(&b)), &b, 1e-9));
    }

    #[test]
    fn identity_is_neutral(a in loc()) {
        prop_assert!(close(&a.compose(&Location::identity()), &a, 1e-12));
        prop_assert!(close(&Location::identity().compose(&a), &a, 1e-12));
    }

    #[test]
    fn angles_stay_in_range(a in -1e3..1e3f64) {
        let n = normalize_angle(a);
        prop_assert!(n > -PI && n <= PI);
        prop_assert!(((a - n) / (2.0 * PI) - ((a - n) / (2.0 * PI)).round()).abs() < 1e-9);
    }

    #[test]
    fn point_transforms_invert(a in loc(), px in -10.0..10.0f64, py in -10.0..10.0f64) {
        let p = nalgebra::Vector2::new(px, py);
        let q = a.inverse_transform_point(&a.transform_point(&p));
        prop_assert!((q - p).norm() < 1e-9);
        // transform_point agrees with composition
        let c = a.compose(&Location::new(px, py, 0.0));
        let t = a.transform_point(&p);
        prop_assert!((c.x - t.x).abs() < 1e-9 && (c.y - t.y).abs() < 1e-9);
    }
}

#[test]
fn normalize_angle_boundaries() {
    assert!((normalize_angle(PI) - PI).abs() < 1e-15);
    assert!((normalize_angle(-PI) - PI).abs() < 1e-15);
    assert!((normalize_angle(2.0 * PI)).abs() < 1e-15);
    assert!(normalize_angle(f64::NAN).is_nan());
    assert!((normalize_angle(-3.0 * PI) - PI).abs() < 1e-12);
}

#[test]
fn serde_round_trip() {
    let a = Location::new(1.5, -2.25, 0.75);
    let s = serde_json::to_string(&a).unwrap();
    let b: Location = serde_json::from_str(&s).unwrap();
    assert_eq!(a, b);
}
