//! Adam (β = 0.9, 0.999, ε = 1e-8, as torch.optim.Adam), with its moments
//! exposed so that a checkpoint holds the whole optimiser state.

use candle_core::Tensor;
use candle_core::backprop::GradStore;

use crate::error::Result;
use crate::nets::Param;

/// Adam over a fixed list of parameters.
#[derive(Debug)]
pub struct Adam {
    /// Learning rate (the KL rule changes it between minibatches).
    pub lr: f64,
    pub(crate) step: u64,
    pub(crate) m: Vec<Tensor>,
    pub(crate) v: Vec<Tensor>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: &[Param], lr: f64) -> Result<Self> {
        let zeros = |p: &Param| p.var.as_tensor().zeros_like();
        Ok(Adam {
            lr,
            step: 0,
            m: params
                .iter()
                .map(zeros)
                .collect::<candle_core::Result<_>>()?,
            v: params
                .iter()
                .map(zeros)
                .collect::<candle_core::Result<_>>()?,
        })
    }

    /// Global L2 norm of the gradients of `params`.
    pub fn grad_norm(params: &[Param], grads: &GradStore) -> Result<f64> {
        let mut sq = 0.0f64;
        for p in params {
            if let Some(g) = grads.get(p.var.as_tensor()) {
                sq += g
                    .sqr()?
                    .sum_all()?
                    .to_dtype(candle_core::DType::F64)?
                    .to_scalar::<f64>()?;
            }
        }
        Ok(sq.sqrt())
    }

    /// One step with every gradient multiplied by `scale` (gradient clipping).
    pub fn step(&mut self, params: &[Param], grads: &GradStore, scale: f64) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - BETA1.powi(t);
        let bc2 = 1.0 - BETA2.powi(t);
        for (i, p) in params.iter().enumerate() {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            // Gradients, moments and the new weights are plain values: detach
            // them, or every step would chain onto the previous step's graph.
            let g = g.detach().affine(scale, 0.0)?;
            let m = self.m[i]
                .affine(BETA1, 0.0)?
                .add(&g.affine(1.0 - BETA1, 0.0)?)?;
            let v = self.v[i]
                .affine(BETA2, 0.0)?
                .add(&g.sqr()?.affine(1.0 - BETA2, 0.0)?)?;
            let update = m
                .affine(1.0 / bc1, 0.0)?
                .div(&v.affine(1.0 / bc2, 0.0)?.sqrt()?.affine(1.0, EPS)?)?
                .affine(self.lr, 0.0)?;
            p.var
                .set(&p.var.as_tensor().detach().sub(&update)?.detach())?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(())
    }
}
