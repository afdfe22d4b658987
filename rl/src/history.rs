//! Observation history: the last K observations of each environment,
//! concatenated oldest first (the paper stacks 5 control steps).

/// A per-environment ring of the last `depth` observations.
#[derive(Clone, Debug, PartialEq)]
pub struct HistoryStack {
    depth: usize,
    dim: usize,
    /// env-major: env i's frames at `[i * depth * dim ..]`, oldest first.
    frames: Vec<f32>,
}

impl HistoryStack {
    /// Stacks of `depth` frames of `dim` values for `envs` environments.
    pub fn new(envs: usize, dim: usize, depth: usize) -> Self {
        HistoryStack {
            depth,
            dim,
            frames: vec![0.0; envs * dim * depth.max(1)],
        }
    }

    /// Size of one stacked observation.
    pub fn stacked_dim(&self) -> usize {
        self.dim * self.depth
    }

    /// Fills env `i`'s whole history with `obs` (at an episode start).
    pub fn reset(&mut self, i: usize, obs: &[f32]) {
        let s = self.stacked_dim();
        for k in 0..self.depth {
            self.frames[i * s + k * self.dim..i * s + (k + 1) * self.dim].copy_from_slice(obs);
        }
    }

    /// Appends env `i`'s newest observation, dropping its oldest.
    pub fn push(&mut self, i: usize, obs: &[f32]) {
        let s = self.stacked_dim();
        let env = &mut self.frames[i * s..(i + 1) * s];
        env.copy_within(self.dim.., 0);
        env[s - self.dim..].copy_from_slice(obs);
    }

    /// All stacked observations, env-major.
    pub fn stacked(&self) -> &[f32] {
        &self.frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_frames_oldest_first() {
        let mut h = HistoryStack::new(2, 2, 3);
        h.reset(0, &[1.0, 1.0]);
        h.push(0, &[2.0, 2.0]);
        h.push(0, &[3.0, 3.0]);
        h.push(0, &[4.0, 4.0]);
        assert_eq!(&h.stacked()[..6], &[2.0, 2.0, 3.0, 3.0, 4.0, 4.0]);
        assert_eq!(&h.stacked()[6..], &[0.0; 6]);
    }
}
