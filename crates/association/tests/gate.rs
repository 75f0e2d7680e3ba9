#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The χ² quantiles, against tabulated values and against statrs' CDF.

use approx::assert_relative_eq;
use cps_association::{AssocError, ChiSquareGate, chi2_quantile};
use proptest::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF};

#[test]
fn tabulated_quantiles() {
    // Abramowitz & Stegun table 26.8 / NIST handbook values.
    let table = [
        (1, 0.05, 3.841_458_820_694_124),
        (2, 0.05, 5.991_464_547_107_979),
        (3, 0.05, 7.814_727_903_251_178),
        (1, 0.01, 6.634_896_601_021_213),
        (2, 0.01, 9.210_340_371_976_182),
        (10, 0.01, 23.209_251_158_954_36),
        (30, 0.05, 43.772_971_825_742_19),
        (100, 0.001, 149.449_252_779_944_5),
    ];
    for (m, a, q) in table {
        assert_relative_eq!(chi2_quantile(m, a).unwrap(), q, max_relative = 1e-10);
    }
}

#[test]
fn invalid_inputs_are_errors() {
    assert_eq!(
        chi2_quantile(2, 0.0),
        Err(AssocError::InvalidAlpha { alpha: 0.0 })
    );
    assert_eq!(
        chi2_quantile(2, 1.0),
        Err(AssocError::InvalidAlpha { alpha: 1.0 })
    );
    assert!(matches!(
        chi2_quantile(2, f64::NAN),
        Err(AssocError::InvalidAlpha { .. })
    ));
    assert_eq!(
        chi2_quantile(0, 0.05),
        Err(AssocError::InvalidDof { dof: 0 })
    );
    assert!(ChiSquareGate::new(-0.1).is_err());
}

#[test]
fn gate_caches_and_extends() {
    let g = ChiSquareGate::with_max_dof(0.05, 4).unwrap();
    assert_relative_eq!(g.threshold(2), 5.991_464_547_107_979, max_relative = 1e-12);
    assert_relative_eq!(g.threshold(30), 43.772_971_825_742_19, max_relative = 1e-10);
    assert_relative_eq!(g.threshold(0), 0.0);
    assert!(g.accepts(5.9, 2) && !g.accepts(6.0, 2));
    assert_relative_eq!(ChiSquareGate::default().alpha(), 0.05);
}

proptest! {
    #[test]
    fn quantile_inverts_the_survival_function(m in 1usize..150, la in -6.0f64..-0.3) {
        let alpha = 10f64.powf(la);
        let q = chi2_quantile(m, alpha).unwrap();
        let sf = ChiSquared::new(m as f64).unwrap().sf(q);
        prop_assert!((sf - alpha).abs() <= 1e-9 * alpha, "m={m} α={alpha} q={q} sf={sf}");
    }
}
