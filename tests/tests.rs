//! End-to-end tests of the whole pipeline (one integration binary).

mod bad_input;

mod commands;

mod e2e;

mod montecarlo;

mod realdata_laser;

mod realdata_mrclam;

mod ros2;
mod vision_cli;

#[test]
fn crates_link() {
    let x = cps::spmodel::Location::new(1.0, 2.0, 0.5);
    assert!((x.compose(&x.inverse()).x).abs() < 1e-12);
}
