//! The varying BSM1 influent of the data sets that identify the influent-input surrogates
//! (model names ending in [`crate::surrogate::INFLUENT_SUFFIX`]).
//!
//! The influent is the IWA dry-weather file repeated with its 14-day period, each of its 14
//! channels (13 concentrations and Q0) multiplied by its own seeded random factor
//!
//! ```text
//! d_j(t) = d_dry,j(t mod T) (1 + a_j(t)),   a_j piecewise linear between knots,
//! knot values uniform in [-variation, variation], knot spacing hold_min..=hold_max samples
//! ```
//!
//! so that the diurnal profile of the file is what the models see, while the channels, which
//! move together in the file (their daily profiles are nearly proportional), are not collinear
//! in the training data: without the factors the influent's effect on the outputs could not
//! be attributed to a channel. With `variation = 0` it is the file itself (the validation
//! data: open-loop error on the dry-weather file). Channels that are zero in the file stay
//! zero. The series is sampled on the file's 15-min grid and interpolated linearly like any
//! influent file.
use anyhow::{bail, Result};
use models::bsm1::influent::Influent;
use serde::{Deserialize, Serialize};

use super::rng::Stream;

/// How a data set's influent varies (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InfluentSignal {
    /// The base influent file: `dry` (the IWA dry-weather file).
    pub base: String,
    /// Largest relative deviation of a channel's factor from 1.
    pub variation: f64,
    /// Knot spacing of the factors, in data samples.
    pub hold_min: usize,
    pub hold_max: usize,
}

/// Offset of the influent factors' random stream from the data set's seed (the input signal
/// uses the seed itself).
const STREAM_OFFSET: u64 = 0x1f1u64 << 32;

impl InfluentSignal {
    /// The training influent: the dry-weather file with factors within +-20 %, knots every
    /// 8..48 samples (4..24 h at BSM1's 30-min sampling).
    pub fn training() -> Self {
        InfluentSignal {
            base: "dry".into(),
            variation: 0.2,
            hold_min: 8,
            hold_max: 48,
        }
    }

    /// The dry-weather file itself (validation).
    pub fn dry_file() -> Self {
        InfluentSignal {
            variation: 0.0,
            ..Self::training()
        }
    }

    /// The influent over `samples` samples of `ts` days (one sample beyond, so that the last
    /// interval is covered), from the stream of `seed`.
    pub fn series(&self, samples: usize, ts: f64, seed: u64) -> Result<Influent> {
        if !(0.0..1.0).contains(&self.variation)
            || self.hold_min == 0
            || self.hold_max < self.hold_min
        {
            bail!(
                "influent signal needs 0 <= variation < 1 and 1 <= hold_min <= hold_max (got {}, {}, {})",
                self.variation,
                self.hold_min,
                self.hold_max
            );
        }
        let base = Influent::named(&self.base)?;
        let Some((t0, t1)) = base.span() else {
            bail!("influent signal base '{}' is not a file", self.base);
        };
        let period = t1 - t0;
        let dt = models::bsm1::influent_files::SAMPLE_INTERVAL;
        let t_end = (samples + 1) as f64 * ts;
        let n = (t_end / dt).ceil() as usize + 1;
        // Knots of the factors on the data grid: (time, value) per channel.
        let mut rng = Stream::new(seed.wrapping_add(STREAM_OFFSET));
        let knots: Vec<Vec<(f64, f64)>> = (0..14)
            .map(|_| {
                let mut k = vec![(0.0, self.draw(&mut rng))];
                let mut t = 0.0;
                while t < t_end {
                    t += rng.int(self.hold_min, self.hold_max) as f64 * ts;
                    k.push((t, self.draw(&mut rng)));
                }
                k
            })
            .collect();
        let factor = |j: usize, t: f64| -> f64 {
            let k = &knots[j];
            let i = k.partition_point(|&(s, _)| s <= t).clamp(1, k.len() - 1);
            let ((ta, a), (tb, b)) = (k[i - 1], k[i]);
            1.0 + a + (b - a) * ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
        };
        let mut ts_out = Vec::with_capacity(n);
        let mut ds = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 * dt;
            let mut d = base.at(t0 + (t % period));
            for (j, v) in d.iter_mut().enumerate() {
                *v *= factor(j, t);
            }
            ts_out.push(t);
            ds.push(d);
        }
        Ok(Influent::Series { t: ts_out, d: ds })
    }

    fn draw(&self, rng: &mut Stream) -> f64 {
        self.variation * (2.0 * rng.uniform() - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without variation the series is the dry-weather file at its own sample times (for the
    /// first period), and the factors stay within +-variation otherwise.
    #[test]
    fn series_is_the_file_without_variation_and_bounded_with_it() {
        let file = Influent::named("dry").unwrap();
        let ts = 1.0 / 48.0;
        let plain = InfluentSignal::dry_file().series(96, ts, 1).unwrap();
        for k in 0..96 {
            let t = k as f64 / 96.0;
            for (a, b) in plain.at(t).iter().zip(file.at(t)) {
                assert!(
                    (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                    "t = {t}: {a} vs {b}"
                );
            }
        }
        let varied = InfluentSignal::training().series(400, ts, 1).unwrap();
        let mut moved = false;
        for k in 0..800 {
            let t = k as f64 / 96.0;
            let (a, b) = (varied.at(t), file.at(t));
            for j in 0..14 {
                if b[j] == 0.0 {
                    assert_eq!(a[j], 0.0);
                } else {
                    let f = a[j] / b[j];
                    assert!((0.8 - 1e-12..=1.2 + 1e-12).contains(&f), "factor {f}");
                    moved |= (f - 1.0).abs() > 0.05;
                }
            }
        }
        assert!(moved, "the factors vary");
        assert_eq!(
            InfluentSignal::training().series(400, ts, 1).unwrap(),
            varied,
            "same seed, same influent"
        );
    }
}
