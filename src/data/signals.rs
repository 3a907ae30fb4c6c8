//! Excitation signals of the study (shared/STUDY.md), seeded and reproducible.
use serde::{Deserialize, Serialize};

use super::rng::Stream;

/// Multi-level signal: each input independently takes one of `levels` equally spaced values of
/// its range [lo, hi], held for a uniformly random number of samples in hold_min..=hold_max.
/// Study (alkylation): 5 levels, holds 10..16 samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiLevel {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub levels: usize,
    pub hold_min: usize,
    pub hold_max: usize,
}

/// PRBS between `lo` and `hi` per input with random holds, plus a second, faster PRBS of random
/// amplitude in [0, step_fraction (hi - lo)] on top (study, BSM1: steps up to 10 % of the range),
/// clipped to the input bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrbsWithSteps {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub hold_min: usize,
    pub hold_max: usize,
    pub step_fraction: f64,
    pub step_hold_min: usize,
    pub step_hold_max: usize,
    pub bounds_lo: Vec<f64>,
    pub bounds_hi: Vec<f64>,
}

/// The signal families.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Signal {
    MultiLevel(MultiLevel),
    PrbsWithSteps(PrbsWithSteps),
}

impl Signal {
    /// `n` samples of the signal (rows = samples, columns = inputs) from the stream `seed`.
    pub fn generate(&self, n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = Stream::new(seed);
        match self {
            Signal::MultiLevel(s) => {
                let nu = s.lo.len();
                let mut cols = Vec::with_capacity(nu);
                for j in 0..nu {
                    let mut col = Vec::with_capacity(n);
                    while col.len() < n {
                        let level = rng.int(0, s.levels - 1);
                        let v =
                            s.lo[j] + (s.hi[j] - s.lo[j]) * level as f64 / (s.levels - 1) as f64;
                        let hold = rng.int(s.hold_min, s.hold_max);
                        col.extend(std::iter::repeat_n(v, hold.min(n - col.len())));
                    }
                    cols.push(col);
                }
                (0..n)
                    .map(|k| (0..nu).map(|j| cols[j][k]).collect())
                    .collect()
            }
            Signal::PrbsWithSteps(s) => {
                let nu = s.lo.len();
                let mut cols = Vec::with_capacity(nu);
                for j in 0..nu {
                    let mut base = Vec::with_capacity(n);
                    let mut high = rng.uniform() < 0.5;
                    while base.len() < n {
                        let hold = rng.int(s.hold_min, s.hold_max);
                        let v = if high { s.hi[j] } else { s.lo[j] };
                        base.extend(std::iter::repeat_n(v, hold.min(n - base.len())));
                        high = !high;
                    }
                    let mut col = Vec::with_capacity(n);
                    let mut sign = 1.0;
                    while col.len() < n {
                        let hold = rng.int(s.step_hold_min, s.step_hold_max);
                        let amp = rng.uniform() * s.step_fraction * (s.hi[j] - s.lo[j]);
                        for _ in 0..hold.min(n - col.len()) {
                            let k = col.len();
                            col.push((base[k] + sign * amp).clamp(s.bounds_lo[j], s.bounds_hi[j]));
                        }
                        sign = -sign;
                    }
                    cols.push(col);
                }
                (0..n)
                    .map(|k| (0..nu).map(|j| cols[j][k]).collect())
                    .collect()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multilevel_uses_levels_and_holds() {
        let s = Signal::MultiLevel(MultiLevel {
            lo: vec![-1.0; 2],
            hi: vec![1.0; 2],
            levels: 5,
            hold_min: 10,
            hold_max: 16,
        });
        let u = s.generate(500, 3);
        assert_eq!(u.len(), 500);
        for row in &u {
            for v in row {
                assert!([-1.0, -0.5, 0.0, 0.5, 1.0].contains(v), "{v}");
            }
        }
        // Runs of equal values are at least 10 long except at the very end (or when a new hold
        // draws the same level, which makes a run longer).
        let col: Vec<f64> = u.iter().map(|r| r[0]).collect();
        let mut run = 1;
        for k in 1..col.len() {
            if col[k] == col[k - 1] {
                run += 1;
            } else {
                assert!(run >= 10, "run of {run} ending at {k}");
                run = 1;
            }
        }
        assert_eq!(s.generate(500, 3), u, "same seed, same signal");
        assert_ne!(s.generate(500, 4), u, "other seed, other signal");
    }
}
