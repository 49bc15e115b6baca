//! What the model's tests share: the Table I model and random configurations.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::coords::VecQ;
use super::model::Srms;
use super::params::SrmsParams;

pub(super) fn model() -> Srms {
    Srms::new(SrmsParams::default()).unwrap()
}

pub(super) fn random_q(rng: &mut ChaCha8Rng) -> VecQ {
    let mut q = VecQ::zeros();
    for i in 0..6 {
        q[i] = rng.random_range(-1.5..1.5);
    }
    for i in 6..18 {
        q[i] = rng.random_range(-0.05..0.05);
    }
    q
}
