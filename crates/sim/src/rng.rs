//! Seeded random streams. Every independent piece of work (the trajectory, the laser at step
//! k, camera c at step k, …) draws from its own `ChaCha8` stream derived from the scenario seed,
//! so results do not depend on the order in which rayon runs the work or on the thread count.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Stream identifiers (the high 16 bits of the ChaCha stream number).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub(crate) enum Stream {
    Placement = 1,
    Odometry = 2,
    Laser = 3,
    Camera = 4,
    Map = 5,
    Calibration = 6,
}

/// The random stream for `(stream, index)` of `seed`.
pub(crate) fn rng_for(seed: u64, stream: Stream, index: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(((stream as u64) << 48) ^ index);
    r
}

/// A standard normal draw.
#[inline]
pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    use rand::Rng;
    rng.sample::<f64, _>(rand_distr::StandardNormal)
}
