//! Running observation normalisation (mean and variance over every sample
//! seen, as rsl_rl's EmpiricalNormalization).

use serde::{Deserialize, Serialize};

/// Running mean and variance per feature.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Samples seen.
    pub count: f64,
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running (population) variance.
    pub var: Vec<f64>,
}

impl Normalizer {
    /// A normaliser for `dim` features.
    pub fn new(dim: usize) -> Self {
        Normalizer {
            count: 0.0,
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
        }
    }

    /// Folds a batch (row-major, `dim` columns) into the statistics
    /// (Chan et al.'s parallel update).
    pub fn update(&mut self, batch: &[f32]) {
        let dim = self.mean.len();
        let n = (batch.len() / dim) as f64;
        if n == 0.0 {
            return;
        }
        for j in 0..dim {
            let col = batch.iter().skip(j).step_by(dim).map(|x| *x as f64);
            let bm = col.clone().sum::<f64>() / n;
            let bv = col.map(|x| (x - bm).powi(2)).sum::<f64>() / n;
            let total = self.count + n;
            let delta = bm - self.mean[j];
            let m2 = self.var[j] * self.count + bv * n + delta * delta * self.count * n / total;
            self.mean[j] += delta * n / total;
            self.var[j] = m2 / total;
        }
        self.count += n;
    }

    /// Normalises a batch in place: (x − mean) / (std + 0.01).
    pub fn apply(&self, batch: &mut [f32]) {
        let dim = self.mean.len();
        for (i, x) in batch.iter_mut().enumerate() {
            let j = i % dim;
            // rsl_rl's EmpiricalNormalization: (x − μ)/(σ + 0.01). The 0.01 keeps
            // a nearly constant input (numerical noise in a planar robot's
            // lateral components) from being blown up into unit-variance noise.
            *x = ((*x as f64 - self.mean[j]) / (self.var[j].sqrt() + 1e-2)) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_equal_batch_stats() {
        let data: Vec<f32> = (0..40)
            .map(|i| (i as f32 * 0.7).sin() * 3.0 + 1.0)
            .collect();
        let mut a = Normalizer::new(2);
        a.update(&data[..16]);
        a.update(&data[16..]);
        let mut b = Normalizer::new(2);
        b.update(&data);
        for j in 0..2 {
            assert!((a.mean[j] - b.mean[j]).abs() < 1e-9 && (a.var[j] - b.var[j]).abs() < 1e-9);
        }
    }
}
