//! A robot sees a vertical edge as a projection ray and pairs it with a map corner: the
//! pairing constraint, its Jacobians and the Mahalanobis test.
//!
//! Run with `cargo run -p cps-spmodel --example ray_meets_corner`.

use cps_spmodel::{EntityKind, Location, Pairing, UncertainLocation, point_entity};
use nalgebra::{DMatrix, Matrix2, Vector2};

fn main() -> Result<(), cps_spmodel::SpError> {
    // Robot at (2, 1) heading 30°, with 5 cm / 2° uncertainty.
    let x_wr = Location::new(2.0, 1.0, 30f64.to_radians());
    let c_r = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
        0.05f64.powi(2),
        0.05f64.powi(2),
        2f64.to_radians().powi(2),
    ]));
    let robot = UncertainLocation::centered(x_wr, EntityKind::Robot, c_r.clone())?;

    // The camera sits 0.3 m ahead of the robot's origin and sees an edge at bearing 10°.
    let x_rc = Location::new(0.3, 0.0, 0.0);
    let x_re = x_rc.compose(&Location::new(0.0, 0.0, 10f64.to_radians()));
    let sigma_theta = 0.2f64.to_radians();
    let c_e = DMatrix::from_row_slice(2, 2, &[1e-8, 0.0, 0.0, sigma_theta.powi(2)]);

    // A corner of the a priori map, measured to 1 mm.
    let corner = point_entity(Vector2::new(5.5, 3.9), Matrix2::identity() * 1e-6)?;

    let p = Pairing::observed(
        &robot.loc,
        EntityKind::Edge,
        &x_re,
        EntityKind::Point,
        &corner.loc,
    )?;
    let d2 = p.mahalanobis_independent(Some(&c_r), &corner.cov, &c_e)?;
    println!("x_EG = {:?}", p.x_eg);
    println!(
        "f = {:.4} m (corner's offset from the ray), in front: {}",
        p.f[0],
        p.in_front()
    );
    println!("H_R = {:.4}", p.h_r);
    println!(
        "D² = {d2:.3} (gate χ²₁(0.95) = 3.841): {}",
        if d2 < 3.841 { "compatible" } else { "rejected" }
    );
    Ok(())
}
