//! proptest strategies for locations and entities (feature `proptest`), reused by the
//! filter and association crates' property tests.

use proptest::prelude::*;

use crate::{EntityKind, Location};

/// Locations with |x|, |y| ≤ `range` metres and any angle in (−π, π].
pub fn location(range: f64) -> impl Strategy<Value = Location> {
    (
        -range..range,
        -range..range,
        -std::f64::consts::PI..std::f64::consts::PI,
    )
        .prop_map(|(x, y, p)| Location::new(x, y, p))
}

/// Small differential locations (|dx|, |dy| ≤ `t` m, |dφ| ≤ `a` rad).
pub fn small_location(t: f64, a: f64) -> impl Strategy<Value = Location> {
    (-t..t, -t..t, -a..a).prop_map(|(x, y, p)| Location::new(x, y, p))
}

/// Any entity kind.
pub fn entity_kind() -> impl Strategy<Value = EntityKind> {
    prop_oneof![
        Just(EntityKind::Point),
        Just(EntityKind::Edge),
        Just(EntityKind::Robot)
    ]
}
