//! Adam (β = 0.9, 0.999, ε = 1e-8, as torch.optim.Adam), with its moments
//! exposed so that a checkpoint holds the whole optimiser state.

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor};

use crate::cpu::{Elem, cpu_storage, slice};
use crate::error::Result;
use crate::float::Float;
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
                let g = g.contiguous()?;
                let (s, l) = g.storage_and_layout();
                let s = cpu_storage(&s, "adam")?;
                sq += match g.dtype() {
                    DType::F32 => sum_sq(slice::<f32>(s, l, "adam: gradient")?),
                    DType::F64 => sum_sq(slice::<f64>(s, l, "adam: gradient")?),
                    other => return Err(unsupported(other)),
                };
            }
        }
        Ok(sq.sqrt())
    }

    /// One step with every gradient multiplied by `scale` (gradient clipping).
    pub fn step(&mut self, params: &[Param], grads: &GradStore, scale: f64) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let k = StepConsts {
            lr: self.lr,
            scale,
            bc1: 1.0 - BETA1.powi(t),
            bc2: 1.0 - BETA2.powi(t),
        };
        for (i, p) in params.iter().enumerate() {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            let w = p.var.as_tensor();
            // New plain tensors, outside any graph: the next step must not
            // chain onto this one's.
            let (m, v, w) = match w.dtype() {
                DType::F32 => k.apply::<f32>(g, &self.m[i], &self.v[i], w)?,
                DType::F64 => k.apply::<f64>(g, &self.m[i], &self.v[i], w)?,
                other => return Err(unsupported(other)),
            };
            p.var.set(&w)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}

fn unsupported(d: DType) -> crate::error::RlError {
    crate::error::RlError::invalid("dtype", format!("{d:?} is not supported"))
}

fn sum_sq<T: Float>(v: &[T]) -> f64 {
    v.iter().map(|x| x.to_f64() * x.to_f64()).sum()
}

/// The constants of one Adam step.
struct StepConsts {
    lr: f64,
    scale: f64,
    bc1: f64,
    bc2: f64,
}

impl StepConsts {
    /// (m', v', w') from the gradient, the moments and the weights, in one
    /// pass (in f64) instead of a dozen candle ops each allocating a copy.
    fn apply<T: Elem>(
        &self,
        g: &Tensor,
        m: &Tensor,
        v: &Tensor,
        w: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let shape = w.shape().clone();
        let (g, m, v, w) = (
            g.contiguous()?,
            m.contiguous()?,
            v.contiguous()?,
            w.contiguous()?,
        );
        let (gs, gl) = g.storage_and_layout();
        let (ms, ml) = m.storage_and_layout();
        let (vs, vl) = v.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let g = slice::<T>(cpu_storage(&gs, "adam")?, gl, "adam: gradient")?;
        let m = slice::<T>(cpu_storage(&ms, "adam")?, ml, "adam: m")?;
        let v = slice::<T>(cpu_storage(&vs, "adam")?, vl, "adam: v")?;
        let w = slice::<T>(cpu_storage(&ws, "adam")?, wl, "adam: weights")?;
        let n = w.len();
        let (mut m2, mut v2, mut w2) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for j in 0..n {
            let gj = <T as Float>::to_f64(g[j]) * self.scale;
            let mj = BETA1 * <T as Float>::to_f64(m[j]) + (1.0 - BETA1) * gj;
            let vj = BETA2 * <T as Float>::to_f64(v[j]) + (1.0 - BETA2) * gj * gj;
            let update = self.lr * (mj / self.bc1) / ((vj / self.bc2).sqrt() + EPS);
            m2.push(<T as Float>::from_f64(mj));
            v2.push(<T as Float>::from_f64(vj));
            w2.push(<T as Float>::from_f64(<T as Float>::to_f64(w[j]) - update));
        }
        Ok((
            T::tensor(m2, shape.clone()),
            T::tensor(v2, shape.clone()),
            T::tensor(w2, shape),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// Two steps of torch.optim.Adam's update on two weights, written out.
    #[test]
    fn steps_follow_torch_adam() {
        let dev = Device::Cpu;
        let w = Var::from_vec(vec![1.0f64, -2.0], 2, &dev).unwrap();
        let params = vec![Param {
            name: "w".into(),
            var: w.clone(),
        }];
        let mut adam = Adam::new(&params, 0.1).unwrap();
        // Loss Σ c·w with c = (0.5, −3): gradient c, scaled by 0.5 (clipping).
        let c = Tensor::from_vec(vec![0.5f64, -3.0], 2, &dev).unwrap();
        let (mut m, mut v, mut want) = ([0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
        for t in 1..=2 {
            let grads = w
                .as_tensor()
                .mul(&c)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            assert!(
                (Adam::grad_norm(&params, &grads).unwrap() - (0.25f64 + 9.0).sqrt()).abs() < 1e-12
            );
            adam.step(&params, &grads, 0.5).unwrap();
            for j in 0..2 {
                let g = [0.5, -3.0][j] * 0.5;
                m[j] = 0.9 * m[j] + 0.1 * g;
                v[j] = 0.999 * v[j] + 0.001 * g * g;
                let mh = m[j] / (1.0 - 0.9f64.powi(t));
                let vh = v[j] / (1.0 - 0.999f64.powi(t));
                want[j] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
            let got = w.as_tensor().to_vec1::<f64>().unwrap();
            for j in 0..2 {
                assert!(
                    (got[j] - want[j]).abs() < 1e-12,
                    "step {t}: {got:?} vs {want:?}"
                );
            }
        }
        // The first step moves each weight by lr against its gradient's sign.
        assert!((want[0] - (1.0 - 0.2)).abs() < 0.05);
    }
}
